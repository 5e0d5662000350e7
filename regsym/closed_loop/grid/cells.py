"""A grid's cells before they are simulated: the cells of a grid config (:func:`grid_cells`), the
points of a cell's orbit or torus, whether its steady state is feasible there, the Solution's
error estimate and validity on it, and what to do with the cells where the Solution is not valid
(refuse, warn, skip)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from ...solution.protocol import Solution, steady_state
from ...solution.steady import orbit_w
from ...symbolic.generated import Generated


@dataclass
class Cells:
    """A grid's cells: cell i starts at w0[i] (its orbit, or torus, is the one through it) at
    mu[i]; ``names`` are the columns each cell's row records, ``values`` [n, len(names)] their
    values (one tone: w1(0) and Omega; several tones: every exosystem state and parameter)."""

    names: list[str]
    values: np.ndarray
    w0: np.ndarray
    mu: np.ndarray
    varying: list[str]  # the names of the axes with more than one value, in the table's order
    plant_mu: np.ndarray | None = None  # [n, p] the plant's member where a [mismatch] sets another

    def __len__(self) -> int:
        return len(self.w0)

    def label(self, i: int) -> str:
        """The cell in a message: "cell (w1(0), Omega) = (2, 0.5)", or every value by name."""
        vals = self.values[i]
        if self.names == ["w1", "Omega"] and self.w0.shape[1] == 2:
            return f"cell (w1(0), Omega) = ({vals[0]:g}, {vals[1]:g})"
        return "cell (" + ", ".join(f"{n} = {v:g}" for n, v in zip(self.names, vals)) + ")"


def grid_cells(gen: Generated, cfg) -> Cells:
    """:func:`exo_cells` of the config, each run once per combination of its [mismatch] offsets
    (the offsets varying slowest): the columns ``mismatch_<p>`` (the plant's member minus the
    regulator's) and ``plant_mu``; InputError for a [mismatch] name that is not a family parameter."""
    cells = exo_cells(gen, cfg)
    table = cfg.mismatch.values()
    if not table:
        return cells
    params = list(gen.meta["exo_params"])
    for name in table:
        if name not in gen.family:
            have = ", ".join(gen.family) or "none"
            raise InputError("grid config", f"mismatch.{name}", f"not a family parameter of {gen.name} (it has {have})")
    names = list(table)
    combos = list(itertools.product(*[table[n] for n in reversed(names)]))  # the first name varies fastest
    n = len(cells)
    off = np.array([c[::-1] for c in combos], dtype=float).reshape(len(combos), len(names))
    values = np.vstack([np.column_stack([cells.values, np.repeat(o[None], n, 0)]) for o in off])
    plant = np.vstack([cells.mu] * len(off))
    for k, name in enumerate(names):
        plant[:, params.index(name)] += np.repeat(off[:, k], n)
    return Cells(
        cells.names + [f"mismatch_{nm}" for nm in names],
        values,
        np.vstack([cells.w0] * len(off)),
        np.vstack([cells.mu] * len(off)),
        cells.varying + [f"mismatch_{nm}" for nm in names if len(table[nm]) > 1],
        plant,
    )


def exo_cells(gen: Generated, cfg) -> Cells:
    """The cells of the grid config ``cfg`` for the model ``gen``: one tone, w1(0) x Omega from its
    [w1] and [Omega] sections (w2(0) = 0); several tones or biases, or a family, every combination
    of its [axes] table's values (the first entry varying fastest), an exosystem state it leaves out
    starting at 0 (InputError for a parameter it leaves out, or a name that is neither)."""
    meta = gen.meta
    states, params = list(meta["exo_states"]), list(meta["exo_params"])
    if not cfg.axes_table:
        gen.require_one_tone("a grid of [w1] and [Omega] axes")
        cells = [(a, b) for b in cfg.Omega.values() for a in cfg.w1.values()]
        vals = np.array(cells, dtype=float).reshape(-1, 2)
        w0 = np.column_stack([vals[:, 0], np.zeros(len(vals))])
        varying = [n for n, ax in (("w1", cfg.w1), ("Omega", cfg.Omega)) if len(ax.values()) > 1]
        return Cells(["w1", "Omega"], vals, w0, vals[:, 1:], varying)
    if gen.one_tone and not gen.family:
        raise InputError(
            gen.folder, "axes", "a one-tone model's grid has the [w1] and [Omega] sections, not an [axes] table"
        )
    table = cfg.axes.values()
    for name in table:
        if name not in states + params:
            raise InputError("grid config", f"axes.{name}", f"not an exosystem state or parameter of {gen.name}")
    missing = [p for p in params if p not in table]
    if missing:
        raise InputError("grid config", f"axes.{missing[0]}", "every exosystem parameter needs an axis or a value")
    names = list(table)
    combos = [c[::-1] for c in itertools.product(*[table[n] for n in reversed(names)])]
    given = {n: np.array([c[k] for c in combos], dtype=float) for k, n in enumerate(names)}
    n = len(combos)
    w0 = np.column_stack([given.get(s, np.zeros(n)) for s in states])
    mu = np.column_stack([given[p] for p in params])
    return Cells(states + params, np.column_stack([w0, mu]), w0, mu, [n for n in names if len(table[n]) > 1])


def run_points(gen: Generated, w0, mu, n: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(w [N, nw], mu [N, p]): points of the run from ``w0`` at ``mu``: n on its circle (one
    tone), or the torus lattice through w0 (several tones and biases:
    :func:`regsym.solution.torus_map.torus_points`, about 6 n phase vectors)."""
    mu = np.atleast_1d(np.asarray(mu, dtype=float))
    w0 = np.asarray(w0, dtype=float)
    if gen.one_tone:
        return cell_points(math.hypot(*w0), mu, n)
    from ...solution.torus_map import invariants, torus_points

    inv = [float(v[0]) for v in invariants(gen, w0[None])]
    T = len(gen.tones)
    return torus_points(gen, inv[:T], inv[T:], mu, n)


def run_validity_problem(sol: Solution, w0, mu) -> str | None:
    """Why ``sol`` is not valid for a run from ``w0`` at ``mu``, or None where it is: one tone's run
    follows the circle |w| = |w0| (:func:`validity_problem`), several tones' the torus through w0
    (its first invalid point, :func:`run_points`)."""
    if sol.gen.one_tone:
        return validity_problem(sol, math.hypot(*w0), np.array(mu))
    w, m = run_points(sol.gen, w0, mu)
    with np.errstate(all="ignore"):
        ok = np.asarray(sol.valid(w, m), dtype=bool)
    if ok.all():
        return None
    i = int(np.argmin(ok))
    return sol.invalid_reason(w[i : i + 1], m[i : i + 1])[0] or f"not valid there ({sol.describe_validity()})"


def validity_problem(sol: Solution, radius: float, mu, n: int = 64) -> str | None:
    """Why ``sol`` is not valid on the orbit |w| = radius at ``mu`` (its first invalid point), or
    None where it is valid on all of it: the radius or mu outside its region, or its error
    estimate above tol or unknown."""
    mu = np.atleast_1d(np.asarray(mu, dtype=float))
    w, m = cell_points(radius, mu, n)
    with np.errstate(all="ignore"):
        ok = np.asarray(sol.valid(w, m), dtype=bool)
    if ok.all():
        return None
    i = int(np.argmin(ok))
    why = sol.invalid_reason(w[i : i + 1], m[i : i + 1])[0] or f"not valid there ({sol.describe_validity()})"
    if bool(sol.in_domain(w[i : i + 1], m[i : i + 1])[0]):
        return why
    reg, names, detail = sol.region(), sol.gen.meta["exo_params"], []
    R = reg.radius
    if R is not None:
        if reg.on_orbit and abs(radius - R) > 1e-9 * max(1.0, R):
            detail.append(f"|w| = {radius:g} is not the orbit's radius {R:g}")
        elif not reg.on_orbit and radius > R * (1 + 1e-12):
            detail.append(f"|w| = {radius:g} is beyond the radius {R:g} it is valid for")
    if reg.single_mu:
        ref = reg.mu_lo
        for k, nm in enumerate(names):
            if abs(mu[k] - ref[k]) > 1e-12 * (1 + abs(ref[k])):
                detail.append(f"{nm} = {mu[k]:g} is not the Solution's {nm} = {ref[k]:g}")
    else:
        lo, hi = reg.mu_lo, reg.mu_hi
        for k, nm in enumerate(names):
            if not lo[k] - 1e-12 <= mu[k] <= hi[k] + 1e-12:
                detail.append(f"{nm} = {mu[k]:g} is outside the trained range [{lo[k]:g}, {hi[k]:g}]")
    return (", ".join(detail) + f" (its region: {sol.describe_validity()})") if detail else why


def cell_points(radius: float, mu: np.ndarray, n: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(w [n, 2], mu [n, nmu]): n points on the orbit of a cell, the circle |w| = radius."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    w = orbit_w(radius, th)
    return w, np.repeat(np.atleast_2d(np.asarray(mu, dtype=float)), n, 0)


def orbit_feasible(sol: Solution, w0, mu, n: int = 64) -> bool:
    """Whether the steady state is feasible (inputs within bounds) at the points of the run from
    w0 at mu (:func:`run_points`)."""
    w, m = run_points(sol.gen, w0, mu, n)
    with np.errstate(all="ignore"):
        ss = steady_state(sol, w, m)
    return bool(np.all(ss["feasible"]))


def cell_error_estimate(sol: Solution, w0, mu, n: int = 64) -> dict:
    """{"error_estimate": max of the Solution's estimate over the points of the run from w0 at mu
    (:func:`run_points`; None where the Solution has none, or it is unknown at some point),
    "valid": the Solution is valid on all of them, "estimated": whether the Solution carries an
    estimate at all}."""
    w, m = run_points(sol.gen, w0, mu, n)
    with np.errstate(all="ignore"):
        est = sol.error_estimate(w, m)
        valid = bool(np.all(sol.valid(w, m)))
    if est is None:
        return {"error_estimate": None, "valid": valid, "estimated": False}
    est = np.asarray(est, dtype=float)
    value = float(est.max()) if est.size and np.all(np.isfinite(est)) else None
    return {"error_estimate": value, "valid": valid, "estimated": True}


def validated_region_summary(cells: list[dict], tol: float | None) -> dict:
    """How many cells lie outside the validated region: the estimate above ``tol`` or unknown."""
    est = [c for c in cells if c.get("error_estimate") is not None]
    above = [c for c in est if tol is not None and c["error_estimate"] > tol]
    unknown = len(cells) - len(est)
    return {
        "tol": tol,
        "cells": len(cells),
        "with_estimate": len(est),
        "above_tol": len(above),
        "unknown": unknown,
        "outside_validated": len(above) + unknown,
        "not_valid": sum(1 for c in cells if c.get("valid") is False),
        "worst": max((c["error_estimate"] for c in est), default=None),
    }


INVALID = ("ignore", "refuse", "warn", "skip")


def check_cells_valid(sol, cells: Cells, feasible, estimates, invalid: str, where: str) -> dict[int, str]:
    """Refuse (InputError), warn (RangeWarning) about, or skip (a RangeWarning; the returned {cell
    index: why}, not to be simulated) the feasible cells where ``sol`` is not valid."""
    import warnings

    from ...errors import RangeWarning

    bad = [i for i in range(len(cells)) if feasible[i] and estimates[i] is not None and not estimates[i]["valid"]]
    if not bad:
        return {}

    def why_not(i):
        return run_validity_problem(sol, cells.w0[i], cells.mu[i]) or "not valid there"

    why, cell = why_not(bad[0]), cells.label(bad[0])
    count = f"{len(bad)} of the {int(np.sum(feasible))} cells to simulate are outside the Solution's validity"
    if invalid == "skip":
        warnings.warn(
            f"{where}: {count}: not simulated (valid: false, with the reason in each cell); the first, {cell}: {why}",
            RangeWarning,
            stacklevel=3,
        )
        return {i: why_not(i) for i in bad}
    if invalid == "refuse":
        raise InputError(
            where,
            cell,
            f'{why}; {count} (invalid = "warn" simulates them anyway; or give axes within it in the grid config)',
            remedy={"invalid": "warn"},
        )
    warnings.warn(
        f"{where}: {count}, simulated anyway and marked valid: false; the first, {cell}: {why}",
        RangeWarning,
        stacklevel=3,
    )
    return {}
