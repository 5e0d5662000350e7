"""What the typed configs share (the training's :mod:`regsym.solution.pinn.config`, the grid's
:mod:`regsym.closed_loop.grid.config`): a frozen section's conversion from and to plain mappings, and the
helpers of its checks.

A section is a frozen dataclass deriving from :class:`Section`, with the name of its TOML table in
``_name``; its ``__post_init__`` checks its values and raises InputError(:data:`WHERE`, key,
problem); :meth:`Section.from_mapping` re-raises that naming the file (or what else the values
came from)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any, Self

from .errors import InputError

WHERE = "config"  # where a section built directly (not from a file) says its errors are


def is_number(x) -> bool:
    """An int or a float, not a bool (TOML's numbers)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def is_finite(x) -> bool:
    """A finite number (:func:`is_number`)."""
    return is_number(x) and math.isfinite(x)


def is_int(x) -> bool:
    """An int, not a bool."""
    return isinstance(x, int) and not isinstance(x, bool)


def tuples(x):
    """Lists (nested too) as tuples: what a frozen section holds."""
    return tuple(tuples(v) for v in x) if isinstance(x, (list, tuple)) else x


def plain(x):
    """Tuples (nested too) as lists: the JSON and TOML a section is saved as."""
    return [plain(v) for v in x] if isinstance(x, (list, tuple)) else x


def show(x) -> str:
    """A value in an error message as the config file wrote it (lists, not tuples)."""
    return repr(plain(x))


def bad(key: str, problem: str):
    """Raise the InputError of a section's check (:data:`WHERE`; from_mapping names the file)."""
    raise InputError(WHERE, key, problem)


class Section:
    """What the sections of a typed config share: the name of their TOML table, the checks'
    helpers, the conversion from and to plain mappings."""

    _name = ""  # the section's table in the TOML file and in as_dict()
    _choices: dict[str, tuple[str, ...]] = {}  # key: the strings it may take

    def _key(self, key: str) -> str:
        return f"{self._name}.{key}"

    def _check_choices(self) -> None:
        for key, choices in self._choices.items():
            v = getattr(self, key)
            if not isinstance(v, str) or v not in choices:
                bad(self._key(key), f"{show(v)} is not one of {', '.join(choices)}")

    def _finite(self, key: str, *, lo: float = 0.0, strict: bool = True, optional: bool = False) -> None:
        x = getattr(self, key)
        if x is None and optional:
            return
        ok = x is not None and is_finite(x) and (x > lo if strict else x >= lo)
        if not ok:
            bad(
                self._key(key),
                f"must be a finite number {'>' if strict else '>='} {lo:g}"
                f"{' (or left out)' if optional else ''}, got {show(x)}",
            )

    def _flag(self, key: str) -> None:
        if not isinstance(getattr(self, key), bool):
            bad(self._key(key), f"must be true or false, got {show(getattr(self, key))}")

    def _count(self, key: str, *, lo: int) -> None:
        x = getattr(self, key)
        if not is_int(x) or x < lo:
            bad(self._key(key), f"must be a {'non-negative' if lo == 0 else 'positive'} integer, got {show(x)}")

    def _freeze(self, *keys: str) -> None:
        """The list values of ``keys`` as tuples (a frozen section is immutable all the way down)."""
        for key in keys:
            object.__setattr__(self, key, tuples(getattr(self, key)))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], where: str | Path = WHERE) -> Self:
        """The section of a mapping (e.g. a TOML table): keys left out take their defaults; an
        unknown key, or a bad value, is an InputError naming ``where`` and "section.key"."""
        names = [f.name for f in fields(cls)]  # pyright: ignore[reportArgumentType]
        for key in values:
            if key not in names:
                raise InputError(where, f"{cls._name}.{key}", f"unknown key (have {', '.join(names)})")
        try:
            return cls(**values)
        except InputError as exc:
            raise InputError(where, exc.item, exc.problem) from None

    def as_dict(self) -> dict[str, Any]:
        """The section as plain JSON values, in the fields' order (tuples as lists)."""
        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}  # pyright: ignore[reportArgumentType]


class Sections:
    """What the whole typed configs share (a frozen dataclass of sections, each field's default
    factory its Section class): reading one from a mapping of tables and writing it back."""

    @classmethod
    def section_classes(cls) -> dict[str, type[Section]]:
        """{table name: Section class}, in the fields' order."""
        return {f.name: f.default_factory for f in fields(cls)}  # pyright: ignore[reportArgumentType, reportReturnType]

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], where: str | Path = WHERE) -> Self:
        """The config of a mapping of section tables (a TOML file's, or a saved config's):
        sections and keys left out take their defaults; an unknown one, or a bad value, is an
        InputError naming ``where``."""
        sections = cls.section_classes()
        for section, table in values.items():
            if section not in sections or not isinstance(table, Mapping):
                raise InputError(where, section, f"unknown config section (have {', '.join(sections)})")
        return cls(**{name: sec.from_mapping(values.get(name, {}), where) for name, sec in sections.items()})

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """Plain JSON: one dict per section, in the order the sections and their keys are
        declared, lists where the sections hold tuples (what a result saves of its config)."""
        return {f.name: getattr(self, f.name).as_dict() for f in fields(self)}  # pyright: ignore[reportArgumentType]
