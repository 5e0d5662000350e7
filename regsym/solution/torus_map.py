"""The error map of a Solution over an exosystem of several tones and biases: nodes on tori.

What :mod:`regsym.solution.accuracy` does on orbits (r, mu) for one tone, on tori for several: a
node is a torus (each tone's radius, each bias's value) at a parameter vector mu, its reference
torus collocation (:func:`regsym.solution.baseline.torus.solve_torus`; every tone at radius 0 and
no bias: the trim), its error the worst over every state and input at ``n_phase`` phase vectors of
the torus. The nodes form a tensor grid over the axes (each tone's radius from 0 to R_k, each
bias over its range, each parameter over its range); a point's estimate is SAFETY x the worst
error at the corners of its cell (what the flow keeps: its tones' radii and biases, and its mu),
and the map is refined where a cell's corners straddle tol, as the orbit map is. A kink check
samples the jet along a line through the torus' phases (:func:`kink_indicator`).

The map is a dict ``{"kind": "torus", "axes", "axis_names", "worst" (flat, C order of the axes),
"worst_name", "safety", "n_phase", "worst_by_name", "refined", "kinks", ...}``.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..errors import InputError, NumericalError
from .accuracy import (
    KINK_PHASES,
    SAFETY,
    cached_reference,
    estimate_on_grid,
    refinements,
    steady_state_names,
    summarize,
    with_errors,
)
from .protocol import Solution, steady_state
from .steady import torus_w, trim

DEFAULT_PER_AXIS = 3  # nodes per axis of the coarse grid: 0, R/2, R for a tone; lo, mid, hi otherwise
# the references' harmonics converged to this (relative; the torus solver's default is 1e-10): 1e4 below
# the map's tol 1e-4, and reachable within the dense Jacobian's limit on the helicopter's largest torus
# (2 m x 1 m at 0.8 and 1.3 rad/s: 2e-10 by 16 harmonics per tone, where 1e-10 left the node unknown)
REFERENCE_TOL = 1e-8


def invariants(gen, w: np.ndarray) -> list[np.ndarray]:
    """What the exosystem's flow keeps at points w [N, nw]: each tone's radius, then each bias."""
    w = np.atleast_2d(w)
    return [np.hypot(w[:, i], w[:, j]) for i, j in gen.tones] + [w[:, b] for b in gen.biases]


def torus_points(gen, radii, bias, mu, n_phase: int) -> tuple[np.ndarray, np.ndarray]:
    """(w [n, nw], mu [n, p]): n_phase phase vectors (drawn at random, seed 5) on the torus; one
    point where every radius is 0 (the torus is a point)."""
    T = len(gen.tones)
    n = n_phase if np.any(np.asarray(radii) > 0) else 1
    phases = np.random.default_rng(5).uniform(0, 2 * np.pi, size=(n, T))
    w = torus_w(gen.tones, gen.biases, len(gen.meta["exo_states"]), radii, bias, phases)
    return w, np.repeat(np.atleast_1d(np.asarray(mu, dtype=float))[None], n, 0)


def reference_on_torus(gen, form: str, radii, bias, mu, n_phase: int, anchor: str = "refuse"):
    """(w, mu, steady state by name) of torus collocation on the torus (the trim where it is the
    point w = 0); cached within :func:`regsym.solution.accuracy.cached_references`."""
    radii = [float(r) for r in radii]
    bias = [float(b) for b in bias]
    mu = np.atleast_1d(np.asarray(mu, dtype=float))
    key = ("torus", gen.code_hash, form, tuple(radii), tuple(bias), tuple(mu.tolist()), n_phase, anchor)

    def compute():
        w, m = torus_points(gen, radii, bias, mu, n_phase)
        if not any(radii) and not any(bias):
            t = trim(gen, mu, form, anchor=anchor)
            return w, m, {k: np.array([v]) for k, v in t.items() if k not in ("feasible", "null_dim")}
        from .baseline.torus import solve_torus

        names = gen.meta["exo_states"]
        ref = solve_torus(
            gen,
            radii=radii,
            mu=dict(zip(gen.meta["exo_params"], mu.tolist())),
            bias={names[b]: v for b, v in zip(gen.biases, bias)},
            formulation=form,
            anchor=anchor,
            tol=REFERENCE_TOL,
        )
        return w, m, steady_state(ref, w, m)

    return cached_reference(key, compute)


def torus_error(sol: Solution, radii, bias, mu, n_phase: int = 96) -> dict:
    """{"radii", "bias", "mu", "error": {name: max error}, "worst", "where"} against torus
    collocation, or "error": None and "reason" where the reference fails."""
    mu = np.atleast_1d(np.asarray(mu, dtype=float))
    entry = {"radii": [float(r) for r in radii], "bias": [float(b) for b in bias], "mu": mu.tolist()}
    try:
        w, m, ref = reference_on_torus(sol.gen, sol.formulation, radii, bias, mu, n_phase)
    except NumericalError as exc:
        entry.update(error=None, worst=None, reason=f"no reference: {exc}")
        return entry
    return with_errors(entry, sol, w, m, ref)


def kink_indicator(sol: Solution, radii, bias, mu, n: int = KINK_PHASES) -> float:
    """:func:`regsym.solution.accuracy.kink_indicator` along a line through the torus' phases
    (theta_k = theta_k0 + s a_k, s over one turn, a_k = 1, sqrt 2, sqrt 3, ...: not closed, so the
    second differences are taken along it without wrapping)."""
    T = len(sol.gen.tones)
    s = 2 * np.pi * (np.arange(n) + 0.5) / n
    slopes = np.sqrt(np.arange(1, T + 1))
    phases = 0.3 + s[:, None] * slopes[None, :]
    w = torus_w(sol.gen.tones, sol.gen.biases, len(sol.gen.meta["exo_states"]), radii, bias, phases)
    m = np.repeat(np.atleast_1d(np.asarray(mu, dtype=float))[None], n, 0)
    d1 = np.asarray(sol.jet(w, m)[1], dtype=float)
    if not np.all(np.isfinite(d1)):
        return float("inf")
    dd = np.abs(d1[2:] - 2 * d1[1:-1] + d1[:-2])
    top, med = dd.max(axis=0), np.median(dd, axis=0)
    floor = 1e-12 * np.maximum(1.0, np.abs(d1).max(axis=0))
    ratio = np.where(top <= floor, 0.0, top / np.maximum(med, floor))
    return float(ratio.max(initial=0.0))


def map_axes(gen, radii, bias_lo, bias_hi, mu_lo, mu_hi, per_axis: int = DEFAULT_PER_AXIS) -> tuple[list, list]:
    """(axes, names): each tone's radius 0..R_k, each bias lo..hi, each parameter lo..hi (one
    value where its range is a point), ``per_axis`` values each."""
    names_w = gen.meta["exo_states"]
    axes, names = [], []
    for (i, j), R in zip(gen.tones, radii):
        axes.append(np.linspace(0.0, float(R), per_axis).tolist())
        names.append(f"|({names_w[i]}, {names_w[j]})|")
    for b, lo, hi in zip(gen.biases, bias_lo, bias_hi):
        axes.append(np.linspace(float(lo), float(hi), per_axis).tolist())
        names.append(names_w[b])
    for p, lo, hi in zip(gen.meta["exo_params"], np.atleast_1d(mu_lo), np.atleast_1d(mu_hi)):
        axes.append(np.linspace(float(lo), float(hi), per_axis).tolist() if hi > lo else [float(lo)])
        names.append(p)
    return axes, names


def error_map(
    sol: Solution,
    radii,
    bias_lo,
    bias_hi,
    mu_lo,
    mu_hi,
    per_axis: int = DEFAULT_PER_AXIS,
    n_phase: int = 96,
    *,
    refine_tol: float | None = None,
    max_nodes: int = 0,
    kink_limit: float | None = None,
) -> dict:
    """The worst error at every node of the tensor grid :func:`map_axes`, refined as the orbit map
    is (:func:`regsym.solution.accuracy.refinements`) while ``max_nodes`` allows; with
    ``kink_limit``, each node off w = 0 checked for a kink."""
    T, B = len(sol.gen.tones), len(sol.gen.biases)
    axes, names = map_axes(sol.gen, radii, bias_lo, bias_hi, mu_lo, mu_hi, per_axis)
    nodes: dict[tuple, dict] = {}

    def split(key):
        return list(key[:T]), list(key[T : T + B]), np.array(key[T + B :])

    def measure():
        for key in itertools.product(*axes):
            if key not in nodes:
                r, b, m = split(key)
                nodes[key] = torus_error(sol, r, b, m, n_phase)
                if kink_limit is not None and (any(r) or any(b)):
                    nodes[key]["kink"] = kink_indicator(sol, r, b, m)

    measure()
    base, rounds = len(nodes), 0
    base_axes = [list(a) for a in axes]
    while refine_tol is not None and max_nodes > len(nodes):
        picks = refinements(axes, _values(axes, nodes), refine_tol / SAFETY, max_nodes)
        if not picks:
            break
        for d, x in picks:
            axes[d] = sorted(set(axes[d]) | {x})
        measure()
        rounds += 1
    keys = list(itertools.product(*axes))
    vals = _values(axes, nodes).ravel()
    out = {
        "kind": "torus",
        "axes": axes,
        "axis_names": names,
        "tones": T,
        "biases": B,
        "worst": [None if not np.isfinite(v) else float(v) for v in vals],
        "worst_name": [nodes[k]["where"]["name"] if nodes[k]["error"] is not None else "" for k in keys],
        "safety": SAFETY,
        "n_phase": n_phase,
        "worst_by_name": summarize([nodes[k] for k in keys], steady_state_names(sol))["worst"],
        "refined": {"base_nodes": base, "nodes": len(keys), "rounds": rounds, "base_axes": base_axes},
        "metric": "max over states and inputs of |v - ref| / max(1, |ref|), ref = torus collocation",
    }
    if kink_limit is not None:
        out["kink_limit"] = kink_limit
        out["kink_indicator_max"] = max((nodes[k].get("kink", 0.0) for k in keys), default=0.0)
        out["kinks"] = [list(k) for k in keys if nodes[k].get("kink", 0.0) > kink_limit]
    return out


def _values(axes, nodes) -> np.ndarray:
    vals = [np.nan if nodes[k]["error"] is None else float(nodes[k]["worst"]) for k in itertools.product(*axes)]
    return np.array(vals, dtype=float).reshape([len(a) for a in axes])


def node_errors(emap: dict) -> np.ndarray:
    """The map's node errors, flat (C order of its axes), nan where a node has no reference."""
    return np.array([np.nan if v is None else float(v) for v in emap["worst"]], dtype=float)


def base_nodes(emap: dict) -> np.ndarray:
    """Flat bool: the nodes of the coarse grid the map was refined from."""
    base = emap.get("refined", {}).get("base_axes", emap["axes"])
    on = [np.isin(np.asarray(a, dtype=float), np.asarray(b, dtype=float)) for a, b in zip(emap["axes"], base)]
    return np.array([all(p) for p in itertools.product(*on)], dtype=bool)


def check_error_map(emap, where) -> None:
    """Refuse a torus map whose node count does not match its axes, or whose axes do not rise."""
    try:
        axes = [np.asarray(a, dtype=float) for a in emap["axes"]]
        vals = node_errors(emap)
        n = int(np.prod([len(a) for a in axes]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(where, "error_map", f"malformed ({exc})") from None
    if vals.shape != (n,) or np.any(vals[np.isfinite(vals)] < 0) or not all(np.all(np.diff(a) > 0) for a in axes):
        raise InputError(where, "error_map", f"{vals.shape[0]} node errors do not match its axes ({n} nodes)")


def estimate(emap: dict, gen, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """[N] the map's estimate at points (w, mu): SAFETY x the worst error at the corners of the cell
    of their tones' radii, biases and mu (nan off the map or beside a node without a reference,
    inf beside a kink)."""
    axes = [np.asarray(a, dtype=float) for a in emap["axes"]]
    vals = node_errors(emap).reshape([len(a) for a in axes])
    coords = invariants(gen, w) + [np.atleast_2d(mu)[:, k] for k in range(np.atleast_2d(mu).shape[1])]
    return estimate_on_grid(axes, vals, coords, emap.get("kinks", []), float(emap.get("safety", SAFETY)))
