"""Sectioned TOML configs over defaults: unknown sections or keys are errors naming the file."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

from .errors import InputError
from .infile import regular_file


def read_toml(path: str | Path, what: str = "config") -> dict:
    """The TOML file's content; InputError for a missing file, a path that is not a regular file
    (a folder, a FIFO, a device: regsym.infile), text that is not UTF-8, or invalid TOML."""
    path = regular_file(path, what)
    try:
        return tomllib.loads(path.read_text())
    except UnicodeDecodeError as exc:
        raise InputError(path, "file", f"is not UTF-8 text (byte {exc.start}): not a {what} file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, "toml", str(exc)) from None


def merge(base: dict, override: dict, where: str) -> dict:
    """base with override's values; every section and key of override must exist in base."""
    out = copy.deepcopy(base)
    for section, values in override.items():
        if section not in out or not isinstance(values, dict):
            raise InputError(where, section, f"unknown config section (have {', '.join(out)})")
        for key, v in values.items():
            if key not in out[section]:
                raise InputError(where, f"{section}.{key}", f"unknown key (have {', '.join(out[section])})")
            out[section][key] = v
    return out
