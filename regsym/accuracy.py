"""Accuracy of a Solution on what a controller uses: every state and input, by name.

The error of a name at a point is ``|value - reference| / max(1, |reference|)``: absolute
for small quantities (angles, rates), relative for large ones (thrusts). The reference is
orbit collocation (``regsym.baseline.orbit``), an independent solver of the same equations,
on orbits (r, mu) spread over the domain; at r = 0 it is the trim.

An *error map* is the measured worst error on a grid of (r, mu) nodes. It is stored in a
Solution's ``solution.json`` and gives each point an error estimate: the largest error at the
corners of the grid cell the point lies in, times a safety factor. A node whose reference
could not be computed (no steady state there, or not converged) has an unknown error, so
points next to it get no estimate and are reported as such.
"""

from __future__ import annotations

import itertools

import numpy as np

from .errors import InputError, NumericalError
from .solution import Solution, steady_state
from .steady import orbit_w, trim

SAFETY = 3.0  # estimate = SAFETY * max error at the enclosing cell's corners


def steady_state_names(sol: Solution) -> list[str]:
    """The names of the Solution's states, then its inputs: the columns every error is reported on."""
    return list(sol.gen.meta["states"]) + list(sol.gen.meta["inputs"])


def scaled_errors(values: dict, reference: dict, names: list[str]) -> dict:
    """{name: [N] error} with error = |v - ref| / max(1, |ref|); non-finite values give inf."""
    out = {}
    for n in names:
        v, r = np.asarray(values[n], dtype=float), np.asarray(reference[n], dtype=float)
        e = np.abs(v - r) / np.maximum(1.0, np.abs(r))
        out[n] = np.where(np.isfinite(e), e, np.inf)
    return out


def orbit_points(radius: float, mu: np.ndarray, n_phase: int = 96) -> tuple[np.ndarray, np.ndarray]:
    """(w [n_phase, 2], mu [n_phase, nmu]): n_phase points on the orbit |w| = radius at mu, the
    phases offset by 0.37 of a step from 0."""
    th = 2 * np.pi * (np.arange(n_phase) + 0.37) / n_phase
    w = orbit_w(radius, th)
    return w, np.repeat(np.atleast_1d(mu)[None].astype(float), n_phase, 0)


def reference_on_orbit(gen, form: str, radius: float, mu: np.ndarray, n_phase: int = 96, anchor: str = "refuse"):
    """(w, mu, steady state by name) of orbit collocation on |w| = radius; the trim at radius 0.
    Raises NumericalError where no reference steady state is found, or where it is not unique
    and ``anchor`` is "refuse" (regsym.solvability)."""
    from .baseline.orbit import solve_orbit

    w, m = orbit_points(radius, mu, n_phase if radius > 0 else 1)
    if radius == 0:
        t = trim(gen, mu, form, anchor=anchor)
        return w, m, {k: np.array([v]) for k, v in t.items() if k not in ("feasible", "null_dim")}
    ref = solve_orbit(
        gen,
        radius=radius,
        mu=dict(zip(gen.meta["exo_params"], np.atleast_1d(mu).tolist())),
        formulation=form,
        anchor=anchor,
    )
    return w, m, steady_state(ref, w, m)


def orbit_error(sol: Solution, radius: float, mu, n_phase: int = 96) -> dict:
    """{"radius", "mu", "error": {name: max error}, "worst", "where"} against orbit collocation,
    or with "error": None and "reason" where the reference fails."""
    mu = np.atleast_1d(np.asarray(mu, dtype=float))
    entry = {"radius": float(radius), "mu": mu.tolist()}
    try:
        w, m, ref = reference_on_orbit(sol.gen, sol.formulation, float(radius), mu, n_phase, anchor=sol.anchor)
    except NumericalError as exc:
        entry.update(error=None, worst=None, reason=f"no reference: {exc}")
        return entry
    names = steady_state_names(sol)
    err = scaled_errors(steady_state(sol, w, m), ref, names)
    worst_name = max(names, key=lambda n: float(err[n].max()))
    k = int(np.argmax(err[worst_name]))
    entry.update(
        error={n: float(err[n].max()) for n in names},
        worst=float(err[worst_name].max()),
        where={"name": worst_name, "w": w[k].tolist()},
    )
    return entry


def held_out_orbits(radius: float, mu_lo, mu_hi, n_radius: int = 6, n_mu: int = 5) -> list[tuple[float, np.ndarray]]:
    """Orbits spread over the domain: radii R(k - 1/2)/n_radius and R (between circles on a grid
    of step R/n_radius, and the edge), every mu on a grid of n_mu values per parameter."""
    radii = [radius * (k - 0.5) / n_radius for k in range(1, n_radius + 1)] + [radius]
    return [(r, m) for m in _mu_grid(mu_lo, mu_hi, n_mu) for r in radii]


def _mu_axes(mu_lo, mu_hi, n: int) -> list[np.ndarray]:
    lo, hi = np.atleast_1d(mu_lo).astype(float), np.atleast_1d(mu_hi).astype(float)
    return [np.linspace(a, b, n) if b > a else np.array([a]) for a, b in zip(lo, hi)]


def _mu_grid(mu_lo, mu_hi, n: int) -> list[np.ndarray]:
    axes = _mu_axes(mu_lo, mu_hi, n)
    return [np.array(p) for p in itertools.product(*axes)] if axes else [np.zeros(0)]


def summarize(entries: list[dict], names: list[str]) -> dict:
    """Worst error by name over the orbits that have a reference, and the orbits without one."""
    ok = [e for e in entries if e["error"] is not None]
    worst = {n: max((e["error"][n] for e in ok), default=None) for n in names}
    return {
        "orbits": len(entries),
        "with_reference": len(ok),
        "worst": worst,
        "worst_overall": max((v for v in worst.values() if v is not None), default=None),
    }


# --- the error map -----------------------------------------------------------------------


def error_map(
    sol: Solution, radius: float, mu_lo, mu_hi, n_radius: int = 8, n_mu: int = 8, n_phase: int = 96, progress=None
) -> dict:
    """Worst error over all names at the nodes r in {0, R/n, ..., R} x the mu grid."""
    radii = [radius * k / n_radius for k in range(n_radius + 1)]
    mus = _mu_grid(mu_lo, mu_hi, n_mu)
    worst = np.full((len(radii), len(mus)), np.nan)
    worst_name = [["" for _ in mus] for _ in radii]
    entries = []
    for j, m in enumerate(mus):
        for i, r in enumerate(radii):
            e = orbit_error(sol, r, m, n_phase)
            entries.append(e)
            if e["error"] is not None:
                worst[i, j] = e["worst"]
                worst_name[i][j] = e["where"]["name"]
            if progress is not None:
                progress(e)
    names = steady_state_names(sol)
    return {
        "radii": radii,
        "mu_axes": [a.tolist() for a in _mu_axes(mu_lo, mu_hi, n_mu)],
        "worst": [[None if not np.isfinite(v) else float(v) for v in row] for row in worst],
        "worst_name": worst_name,
        "safety": SAFETY,
        "n_phase": n_phase,
        "worst_by_name": summarize(entries, names)["worst"],
        "metric": "max over states and inputs of |v - ref| / max(1, |ref|), ref = orbit collocation",
    }


def node_errors(emap: dict) -> np.ndarray:
    """The map's node errors [radii, mu nodes] as floats, nan where a node has no reference."""
    return np.array([[np.nan if v is None else float(v) for v in row] for row in emap["worst"]], dtype=float)


def check_error_map(emap, where) -> None:
    """Refuse an error map whose shape does not match its axes (a hand-edited or truncated file)."""
    try:
        shape = (len(emap["radii"]), int(np.prod([len(a) for a in emap["mu_axes"]])))
        vals = node_errors(emap)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(where, "error_map", f"malformed ({exc})") from None
    if vals.shape != shape or np.any(vals[np.isfinite(vals)] < 0) or not np.all(np.diff(emap["radii"]) > 0):
        raise InputError(where, "error_map", f"shape {vals.shape} does not match its axes {shape}")


def estimate(emap: dict, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """[N] error estimate at points (w, mu): SAFETY x the largest node error at the corners of the
    enclosing (r, mu) cell; nan where a corner has no reference or the point is off the map."""
    r = np.hypot(w[:, 0], w[:, 1])
    radii = np.asarray(emap["radii"], dtype=float)
    axes = [np.asarray(a, dtype=float) for a in emap["mu_axes"]]
    vals = node_errors(emap).reshape([len(radii)] + [len(a) for a in axes])
    coords = [r] + [mu[:, k] for k in range(len(axes))]
    grids = [radii] + axes
    corner_idx = []
    inside = np.ones(len(r), dtype=bool)
    for x, g in zip(coords, grids):
        tol = 1e-12 * max(1.0, float(np.abs(g).max()))
        inside &= (x >= g[0] - tol) & (x <= g[-1] + tol)
        if len(g) == 1:
            corner_idx.append([np.zeros(len(x), dtype=int)])
            continue
        i = np.clip(np.searchsorted(g, x, side="right") - 1, 0, len(g) - 2)
        corner_idx.append([i, i + 1])
    out = np.full(len(r), -np.inf)
    for combo in itertools.product(*corner_idx):
        v = vals[tuple(combo)]
        out = np.where(np.isnan(v) | np.isnan(out), np.nan, np.maximum(out, v))
    out = float(emap.get("safety", SAFETY)) * out
    out[~inside] = np.nan
    return out
