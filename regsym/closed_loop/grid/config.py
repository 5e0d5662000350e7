"""The grid's configuration: typed sections with their defaults, TOML files, validation.

A grid config is a frozen :class:`GridConfig` of eight sections: the axes :class:`W1Axis` and
:class:`OmegaAxis` (an :class:`Axis` each) of a one-tone model, the :class:`ExoAxes` of a model
with several tones or biases (one axis or one fixed value per exosystem state and parameter),
the :class:`Mismatch` of a family's plant (its member's offsets from the regulator's),
:class:`Sim`, :class:`Lqr`, :class:`Stabilizer` and :class:`Estimator`. Each section checks the
types, ranges and finiteness of its values when it is built (InputError naming where and
"section.key"; :mod:`regsym.config_checks`), and each function of the grid receives the section
it reads. The fields' defaults are the one place the defaults are written; the axes' are the
helicopter's (the paper's 264 cells), which ``regsym grid`` replaces by the model's and the
Solution's (:func:`regsym.closed_loop.grid.run.default_axes`).

What a grid folder saves (config.json's ``grid``) is :meth:`GridConfig.as_dict`: plain JSON with
lists where the sections hold tuples, the values as the file gave them (an integer stays one; an
empty ``axes`` or ``mismatch`` left out, so a one-tone grid's config is what it was before those
sections existed);
:meth:`GridConfig.from_mapping` reads it back."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Self

import numpy as np

from ...config_checks import Section, Sections, bad, is_finite, is_int, show
from ...errors import InputError
from ...tomlconfig import merge, read_toml
from .. import DISCRETE_STEPS
from ..estimator import EstimatorGains
from ..paper_pd import STABILIZERS
from ..simulate import LQR_Q, LQR_R, MAX_STEPS

MAX_AXIS = 10_000  # the most values on one grid axis


@dataclass(frozen=True)
class Axis(Section):
    """One axis of the grid: start..stop inclusive in steps of ``step`` > 0, at most
    :data:`MAX_AXIS` values (:meth:`values`). :class:`W1Axis` and :class:`OmegaAxis` are the
    grid's two, with their section names and defaults."""

    _name = "axis"

    start: float
    stop: float
    step: float

    def __post_init__(self):
        for key in ("start", "stop", "step"):
            v = getattr(self, key)
            if not is_finite(v):
                bad(self._key(key), f"must be a finite number, got {v!r}")
        if not self.step > 0:
            bad(self._key("step"), f"must be positive, got {self.step!r}")
        if not self.stop >= self.start:
            bad(self._key("stop"), f"{self.stop!r} is below start {self.start!r}: the axis is empty")
        n = (self.stop - self.start) / self.step + 1
        if n > MAX_AXIS:
            bad(self._key("step"), f"gives {n:.3g} values; at most {MAX_AXIS} are allowed")

    def values(self) -> np.ndarray:
        """The axis' values, rounded to 10 decimals (stop included within 1e-9)."""
        return np.round(np.arange(self.start, self.stop + 1e-9, self.step), 10)


@dataclass(frozen=True)
class W1Axis(Axis):
    """The w1(0) axis: each cell's orbit starts at (w1(0), 0)."""

    _name = "w1"

    start: float = 0.25
    stop: float = 6.0
    step: float = 0.25


@dataclass(frozen=True)
class OmegaAxis(Axis):
    """The Omega axis: each cell's exosystem frequency."""

    _name = "Omega"

    start: float = 0.25
    stop: float = 1.5
    step: float = 0.125


@dataclass(frozen=True)
class ExoAxes(Section):
    """The ``[axes]`` table of a model with several tones or biases, or a family: for each
    exosystem state (its initial value) and parameter (a family's too), an axis
    ``{start, stop, step}`` (as :class:`Axis`) or one fixed number. A cell is one combination of
    the axes' values (the first axis varies fastest); the run starts at that w(0) and follows its
    orbit or torus. Empty for a one-tone model without a family (its [w1] and [Omega] sections
    are its axes)."""

    _name = "axes"

    items: tuple = ()  # ((name, value or (start, stop, step)), ...) in the table's order

    def __post_init__(self):
        for name, v in self.items:
            if isinstance(v, tuple):
                try:
                    Axis(*v)
                except InputError as exc:
                    bad(f"{self._name}.{name}.{exc.item.split('.')[-1]}", exc.problem)
            elif not is_finite(v):
                bad(f"{self._name}.{name}", f"must be a finite number or a table {{start, stop, step}}, got {show(v)}")

    @classmethod
    def from_mapping(cls, values: Mapping, where: str | Path = "config") -> Self:
        """The axes of a table {name: number or {start, stop, step}}; InputError naming ``where``
        and "axes.name" for anything else."""
        items = []
        for name, v in values.items():
            if isinstance(v, Mapping):
                keys = ("start", "stop", "step")
                if set(v) != set(keys):
                    got = ", ".join(v) or "none"
                    raise InputError(
                        where, f"{cls._name}.{name}", f"an axis needs exactly start, stop and step, got {got}"
                    )
                v = tuple(v[k] for k in keys)
            items.append((str(name), v))
        try:
            return cls(tuple(items))
        except InputError as exc:
            raise InputError(where, exc.item, exc.problem) from None

    def as_dict(self) -> dict:
        """{name: number or {start, stop, step}}, in the table's order."""
        return {name: dict(zip(("start", "stop", "step"), v)) if isinstance(v, tuple) else v for name, v in self.items}

    def values(self) -> dict[str, np.ndarray]:
        """{name: the values it takes}: an axis' (:meth:`Axis.values`), or the one fixed value."""
        return {name: Axis(*v).values() if isinstance(v, tuple) else np.array([float(v)]) for name, v in self.items}


@dataclass(frozen=True)
class Mismatch(ExoAxes):
    """The ``[mismatch]`` table of a model with a family: for each family parameter, the plant's
    member minus the regulator's, one offset or an axis of them ``{start, stop, step}``. Every
    cell of the grid runs once per combination (the offsets vary slowest): the regulator at the
    cell's member, the plant and its error at the member plus the offset (the robustness map).
    Empty: the plant is the regulator's member."""

    _name = "mismatch"


@dataclass(frozen=True)
class Sim(Section):
    """Each cell's closed-loop run: horizon T and RK4 step dt (1 to MAX_STEPS steps), and the
    state bound beyond which a run counts as diverged. A model in discrete time runs ``steps``
    samples instead (default :data:`regsym.closed_loop.DISCRETE_STEPS`; T and dt do not apply):
    :meth:`check_time` says which of them a model takes."""

    _name = "sim"

    T: float = 30.0
    dt: float = 0.01
    state_bound: float = 1e3
    steps: int | None = None

    def __post_init__(self):
        for key in ("T", "dt", "state_bound"):
            v = getattr(self, key)
            if not (is_finite(v) and v > 0):
                bad(self._key(key), f"must be a finite positive number, got {v!r}")
        steps = round(self.T / self.dt)
        if not 1 <= steps <= MAX_STEPS:
            bad("sim.dt", f"T / dt gives {self.T / self.dt:.3g} steps; between 1 and {MAX_STEPS:.0e} are allowed")
        if self.steps is not None and not (is_int(self.steps) and 1 <= self.steps <= MAX_STEPS):
            bad("sim.steps", f"must be a whole number of samples from 1 to {MAX_STEPS:.0e}, got {show(self.steps)}")

    def as_dict(self) -> dict:
        """:meth:`Section.as_dict`, without ``steps`` where it is not given (a continuous-time grid's
        config is what it was before the key existed)."""
        out = super().as_dict()
        if self.steps is None:
            del out["steps"]
        return out

    def check_time(self, discrete: bool, name: str, where: str | Path = "grid config") -> int | None:
        """The samples of a discrete-time model's runs (None for continuous time); InputError naming
        ``where`` where the section sets what the model's time does not take (``name``: the model)."""
        if discrete:
            for key in ("T", "dt"):
                if getattr(self, key) != getattr(Sim, key):  # the field's default
                    raise InputError(
                        where, f"sim.{key}", f"{name} is in discrete time: its runs are sim.steps samples, not T and dt"
                    )
            return DISCRETE_STEPS if self.steps is None else int(self.steps)
        if self.steps is not None:
            raise InputError(where, "sim.steps", f"{name} is in continuous time: its runs are T and dt (RK4)")
        return None


def resolve_time(cfg: GridConfig, gen, where: str | Path = "grid config") -> GridConfig:
    """``cfg`` as a grid of ``gen`` runs it: for a discrete-time model its [sim] steps filled in (so
    that a saved config says how many samples); InputError naming ``where`` where [sim] sets what
    the model's time does not take (:meth:`Sim.check_time`), or a [mismatch] with what does not run
    one (a discrete-time model, an [estimator])."""
    steps = cfg.sim.check_time(gen.discrete, gen.name, where)
    names = ", ".join(n for n, _ in cfg.mismatch.items)
    if names and (gen.discrete or cfg.estimator.enabled):
        what = f"{gen.name} is in discrete time" if gen.discrete else "the [estimator] section estimates Omega"
        raise InputError(
            where, f"mismatch.{names}", f"{what}: its grid runs the plant at the regulator's member (no [mismatch])"
        )
    return cfg if steps is None else replace(cfg, sim=replace(cfg.sim, steps=steps))


@dataclass(frozen=True)
class Lqr(Section):
    """The LQR weights of the stabilizer's gain (:func:`regsym.closed_loop.simulate.lqr_gain`): one number for
    every state (q) or input (r), or one per state or input."""

    _name = "lqr"

    q: float | tuple[float, ...] = LQR_Q
    r: float | tuple[float, ...] = LQR_R

    def __post_init__(self):
        self._freeze("q", "r")
        for key in ("q", "r"):
            v = getattr(self, key)
            vals = v if isinstance(v, tuple) else (v,)
            if not vals or not all(is_finite(x) and x > 0 for x in vals):
                bad(self._key(key), f"must be a positive finite number or a list of them, got {show(v)}")


@dataclass(frozen=True)
class Stabilizer(Section):
    """The stabilizer: "lqr" (u = c + K (x - pi)), or the paper's section V law "paper" or
    "paper-relative" (:mod:`regsym.closed_loop.paper_pd`)."""

    _name = "stabilizer"
    _choices = {"kind": STABILIZERS}

    kind: str = "lqr"

    def __post_init__(self):
        self._check_choices()


@dataclass(frozen=True)
class Estimator(Section):
    """Omega unknown, estimated online in each cell (:mod:`regsym.closed_loop.grid.estimated`); on as soon as
    a grid config file has an ``[estimator]`` section (unless it says ``enabled = false``)."""

    _name = "estimator"

    enabled: bool = False
    omega0: float | None = None  # the initial guess of Omega; None: the middle of the Solution's range
    omega0_factor: float | None = None  # or a guess relative to each cell's Omega: omega0 = factor * Omega
    noise: float = 0.0  # standard deviation of the noise on the measured w1 (m)
    seed: int = 0
    compare_known: bool = True  # also run every cell with Omega known (the comparison)
    gain: float = EstimatorGains.gain
    filter_bandwidth: float = EstimatorGains.filter_bandwidth
    observer_bandwidth: float = EstimatorGains.observer_bandwidth

    def __post_init__(self):
        for key in ("enabled", "compare_known"):
            if not isinstance(getattr(self, key), bool):
                bad(self._key(key), f"must be true or false, got {getattr(self, key)!r}")
        for key in ("omega0", "omega0_factor"):
            v = getattr(self, key)
            if v is not None and not (is_finite(v) and v > 0):
                bad(self._key(key), f"must be a finite positive number, got {v!r}")
        if self.omega0 is not None and self.omega0_factor is not None:
            bad("estimator.omega0_factor", "give omega0 or omega0_factor, not both")
        if not (is_finite(self.noise) and self.noise >= 0):
            bad("estimator.noise", f"must be a finite number >= 0 (metres), got {self.noise!r}")
        if not (is_int(self.seed) and self.seed >= 0):
            bad("estimator.seed", f"must be an integer >= 0, got {self.seed!r}")
        try:  # the gains' own check (regsym.closed_loop.estimator), named as this section's keys
            self.gains().check()
        except InputError as exc:
            bad(self._key(exc.item), exc.problem)

    def gains(self) -> EstimatorGains:
        """The section's gains (the projection interval and floor: EstimatorGains' defaults)."""
        return EstimatorGains(
            gain=self.gain, filter_bandwidth=self.filter_bandwidth, observer_bandwidth=self.observer_bandwidth
        )


@dataclass(frozen=True)
class GridConfig(Sections):
    """A grid config: its sections, each checked when built (the fields' defaults are the
    default config). ``as_dict()`` is what a grid folder's config.json saves; :meth:`from_mapping`
    reads it back (or a TOML file's tables)."""

    w1: Axis = field(default_factory=W1Axis)
    Omega: Axis = field(default_factory=OmegaAxis)
    axes: ExoAxes = field(default_factory=ExoAxes)
    mismatch: Mismatch = field(default_factory=Mismatch)
    sim: Sim = field(default_factory=Sim)
    lqr: Lqr = field(default_factory=Lqr)
    stabilizer: Stabilizer = field(default_factory=Stabilizer)
    estimator: Estimator = field(default_factory=Estimator)

    def as_dict(self) -> dict:
        """:meth:`Sections.as_dict`, without the ``axes`` and ``mismatch`` sections where they are
        empty (one tone; no mismatch)."""
        out = super().as_dict()
        for name in ("axes", "mismatch"):
            if not getattr(self, name).items:
                del out[name]
        return out

    @property
    def axes_table(self) -> bool:
        """Whether the cells come from the ``[axes]`` table (several tones or biases, or a family)."""
        return bool(self.axes.items)


def load_grid_config(
    path: str | Path | None, *, axes: Mapping[str, Axis] | ExoAxes | None = None, family: Sequence[str] | None = None
) -> GridConfig:
    """The grid config: the defaults, with ``axes`` (e.g. from
    :func:`regsym.closed_loop.grid.run.default_axes`: {"w1": ..., "Omega": ...} for one tone, an
    :class:`ExoAxes` for several) replacing the default axes (the helicopter's), overridden by the
    TOML file ``path``'s sections (each key it names; an ``[estimator]`` section turns the
    estimator on unless it says ``enabled = false``); checked (InputError naming the file, or
    "defaults", and the key). With an ExoAxes, the one-tone [w1] and [Omega] sections are refused
    and the file's [axes] may name only the exosystem states and parameters the defaults name; its
    [mismatch] only the ``family`` parameters (None: not checked here; the grid's cells check them)."""
    values = GridConfig().as_dict()
    if isinstance(axes, ExoAxes):
        values["axes"] = axes.as_dict()
    elif axes is not None:
        values.update({name: axis.as_dict() for name, axis in axes.items()})
    if path is None:
        return GridConfig.from_mapping(values, "defaults")
    raw = read_toml(path, "grid config")
    if isinstance(axes, ExoAxes):
        for name in ("w1", "Omega"):
            if name in raw:
                raise InputError(
                    path,
                    name,
                    "a section of a one-tone model's grid: this model's axes are the [axes] table "
                    f"(one entry per exosystem state and parameter: {', '.join(axes.as_dict())})",
                )
        if "axes" in raw and isinstance(raw["axes"], dict):
            user = raw.pop("axes")  # the file's entries first, in its order (the first varies fastest)
            values["axes"] = {**user, **{k: v for k, v in values["axes"].items() if k not in user}}
            unknown = [k for k in values["axes"] if k not in axes.as_dict()]
            if unknown:
                raise InputError(
                    path,
                    f"axes.{unknown[0]}",
                    f"not an exosystem state or parameter of the model (have {', '.join(axes.as_dict())})",
                )
    if "mismatch" in raw and isinstance(raw["mismatch"], dict):
        values["mismatch"] = raw.pop("mismatch")
        other = [k for k in values["mismatch"] if family is not None and k not in family]
        if other:
            have = ", ".join(family or ()) or "none"
            raise InputError(path, f"mismatch.{other[0]}", f"not a family parameter of the model (it has {have})")
    values = merge(values, raw, str(path))
    if isinstance(raw.get("estimator"), dict) and "enabled" not in raw["estimator"]:
        values["estimator"]["enabled"] = True
    return GridConfig.from_mapping(values, str(path))
