"""A grid's cells before they are simulated: the points of a cell's orbit, whether its steady state
is feasible there, the Solution's error estimate and validity on it, and what to do with the cells
where the Solution is not valid (refuse, warn, skip)."""

from __future__ import annotations

import math

import numpy as np

from ...errors import InputError
from ...solution.protocol import Solution, steady_state
from ...solution.steady import orbit_w


def run_validity_problem(sol: Solution, w0, mu) -> str | None:
    """Why ``sol`` is not valid for a run from ``w0`` at ``mu``, or None where it is: a harmonic
    exosystem's run follows the circle |w| = |w0| (:func:`validity_problem`), any other is judged
    at w0 itself."""
    if len(w0) == 2:
        return validity_problem(sol, math.hypot(*w0), np.array(mu))
    w, m = np.array([w0], dtype=float), np.array([mu], dtype=float)
    return None if bool(sol.valid(w, m)[0]) else (sol.invalid_reason(w, m)[0] or "not valid there")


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


def orbit_feasible(sol: Solution, radius: float, mu: np.ndarray, n: int = 64) -> bool:
    """Whether the steady state is feasible (inputs within bounds) at n points of the orbit
    |w| = radius at mu."""
    w, m = cell_points(radius, mu, n)
    with np.errstate(all="ignore"):
        ss = steady_state(sol, w, m)
    return bool(np.all(ss["feasible"]))


def cell_error_estimate(sol: Solution, radius: float, mu: np.ndarray, n: int = 64) -> dict:
    """{"error_estimate": max of the Solution's estimate over the cell's orbit (None where the
    Solution has none, or it is unknown at some point), "valid": the Solution is valid on all of
    it, "estimated": whether the Solution carries an estimate at all}."""
    w, m = cell_points(radius, mu, n)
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


def check_cells_valid(sol, cells, feasible, estimates, invalid: str, where: str) -> dict[int, str]:
    """Refuse (InputError), warn (RangeWarning) about, or skip (a RangeWarning; the returned {cell
    index: why}, not to be simulated) the feasible cells where ``sol`` is not valid."""
    import warnings

    from ...errors import RangeWarning

    bad = [i for i in range(len(cells)) if feasible[i] and estimates[i] is not None and not estimates[i]["valid"]]
    if not bad:
        return {}
    a, om = cells[bad[0]]
    why = validity_problem(sol, float(a), np.array([om])) or "not valid there"
    cell = f"cell (w1(0), Omega) = ({a:g}, {om:g})"
    count = f"{len(bad)} of the {int(np.sum(feasible))} cells to simulate are outside the Solution's validity"
    if invalid == "skip":
        warnings.warn(
            f"{where}: {count}: not simulated (valid: false, with the reason in each cell); the first, {cell}: {why}",
            RangeWarning,
            stacklevel=3,
        )
        return {i: validity_problem(sol, float(cells[i][0]), np.array([cells[i][1]])) or "not valid there" for i in bad}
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
