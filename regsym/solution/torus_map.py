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
    kink_ratio,
    measure_and_refine,
    node_values,
    steady_state_names,
    summarize,
    with_errors,
)
from .protocol import Solution, steady_state
from .steady import torus_w, trim

KINK_LINES = 4  # the kink check's lines through each node's torus
MAX_BASE_NODES = 1000  # the coarse torus map's nodes (per_axis ^ axes) refused above
DEFAULT_PER_AXIS = 3  # nodes per axis of the coarse grid: 0, R/2, R for a tone; lo, mid, hi otherwise
# the references' harmonics converged to this (relative; the torus solver's default is 1e-10): 1e4 below
# the map's tol 1e-4, and reachable within the dense Jacobian's limit on the helicopter's largest torus
# (2 m x 1 m at 0.8 and 1.3 rad/s: 2e-10 by 16 harmonics per tone, where 1e-10 left the node unknown)
REFERENCE_TOL = 1e-8


def invariants(gen, w: np.ndarray) -> list[np.ndarray]:
    """What the exosystem's flow keeps at points w [N, nw]: each tone's radius, then each bias."""
    w = np.atleast_2d(w)
    return [np.hypot(w[:, i], w[:, j]) for i, j in gen.tones] + [w[:, b] for b in gen.biases]


def phase_lattice(T: int, n_phase: int) -> np.ndarray:
    """[m^T, T] a lattice of phase vectors, m = max(6, round((6 n_phase)^(1/T))) per tone (two
    tones at n_phase 96: 24 x 24), offset by 0.37 of a step and by a further 1/(k + 2) of a step in
    tone k (off every collocation grid's nodes)."""
    m = max(6, int(round((6 * n_phase) ** (1 / T))))
    axes = [2 * np.pi * (np.arange(m) + 0.37 + 1 / (k + 2)) / m for k in range(T)]
    return np.array(list(itertools.product(*axes)))


def torus_points(gen, radii, bias, mu, n_phase: int) -> tuple[np.ndarray, np.ndarray]:
    """(w [n, nw], mu [n, p]): the :func:`phase_lattice` on the torus; one point where every radius
    is 0 (the torus is a point)."""
    T = len(gen.tones)
    phases = phase_lattice(T, n_phase) if np.any(np.asarray(radii) > 0) else np.zeros((1, T))
    n = len(phases)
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
    """:func:`regsym.solution.accuracy.kink_indicator` along KINK_LINES lines through the torus'
    phases, n / KINK_LINES points each (line j: theta_k = 2 pi j / KINK_LINES + s a_k, s over one
    turn, a = (1, sqrt 2, sqrt 3, ...) rotated by j: not closed, so the second differences are
    taken along each line without wrapping); the largest over the lines."""
    T = len(sol.gen.tones)
    per = n // KINK_LINES
    s = 2 * np.pi * (np.arange(per) + 0.5) / per
    slopes = np.sqrt(np.arange(1, T + 1))
    phases = np.vstack(
        [2 * np.pi * j / KINK_LINES + s[:, None] * np.roll(slopes, j)[None, :] for j in range(KINK_LINES)]
    )
    w = torus_w(sol.gen.tones, sol.gen.biases, len(sol.gen.meta["exo_states"]), radii, bias, phases)
    m = np.repeat(np.atleast_1d(np.asarray(mu, dtype=float))[None], len(w), 0)
    d1 = np.asarray(sol.jet(w, m)[1], dtype=float).reshape(KINK_LINES, per, -1)
    if not np.all(np.isfinite(d1)):
        return float("inf")
    dd = np.abs(d1[:, 2:] - 2 * d1[:, 1:-1] + d1[:, :-2]).reshape(-1, d1.shape[-1])
    return kink_ratio(dd, d1.reshape(-1, d1.shape[-1]))


def map_axes(gen, radii, bias_lo, bias_hi, mu_lo, mu_hi, per_axis: int = DEFAULT_PER_AXIS) -> tuple[list, list]:
    """(axes, names): each tone's radius 0..R_k, each bias lo..hi, each parameter lo..hi (one
    value where its range is a point), ``per_axis`` values each."""
    names_w = gen.meta["exo_states"]
    axes, names = [], []
    for (i, j), R in zip(gen.tones, radii):
        axes.append(np.linspace(0.0, float(R), per_axis).tolist())
        names.append(f"|({names_w[i]}, {names_w[j]})|")
    for b, lo, hi in zip(gen.biases, bias_lo, bias_hi):
        axes.append(np.linspace(float(lo), float(hi), per_axis).tolist() if hi > lo else [float(lo)])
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

    base, rounds, base_axes = measure_and_refine(axes, nodes, measure, refine_tol, max_nodes)
    keys = list(itertools.product(*axes))
    vals = node_values(axes, nodes).ravel()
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


def node_errors(emap: dict) -> np.ndarray:
    """The map's node errors, flat (C order of its axes), nan where a node has no reference."""
    return np.array([np.nan if v is None else float(v) for v in emap["worst"]], dtype=float)


def all_node_errors(emap: dict) -> np.ndarray:
    """[n] every node's error, nan where a node has no reference."""
    return node_errors(emap)


def base_nodes(emap: dict) -> np.ndarray:
    """Flat bool: the nodes of the coarse grid the map was refined from."""
    base = emap.get("refined", {}).get("base_axes", emap["axes"])
    on = [np.isin(np.asarray(a, dtype=float), np.asarray(b, dtype=float)) for a, b in zip(emap["axes"], base)]
    return np.array([all(p) for p in itertools.product(*on)], dtype=bool)


def check_error_map(emap, where, gen, radii, bias_lo, bias_hi, mu_lo, mu_hi) -> None:
    """Refuse a torus map that does not cover the Solution's domain as a map of this code does: one
    axis per tone, bias and parameter, each rising from the domain's lower end (0 for a tone) to
    its upper end; as many node errors as nodes, none negative; the safety factor SAFETY (or
    larger); every kink on a node."""
    try:
        axes = [np.asarray(a, dtype=float) for a in emap["axes"]]
        vals = node_errors(emap)
        n = int(np.prod([len(a) for a in axes]))
        safety = float(emap.get("safety", SAFETY))
        kinks = [np.asarray(k, dtype=float) for k in emap.get("kinks", [])]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(where, "error_map", f"malformed ({exc})") from None
    expected, _ = map_axes(
        gen,
        np.atleast_1d(radii),
        np.atleast_1d(bias_lo),
        np.atleast_1d(bias_hi),
        np.atleast_1d(mu_lo),
        np.atleast_1d(mu_hi),
        2,
    )
    ends = [(a[0], a[-1]) for a in expected]
    if len(axes) != len(ends):
        raise InputError(where, "error_map", f"has {len(axes)} axes; this Solution's domain has {len(ends)}")
    for a, (lo, hi), name in zip(axes, ends, emap.get("axis_names", [""] * len(ends))):
        tol = 1e-9 * max(1.0, abs(lo), abs(hi))
        rises = np.all(np.diff(a) > 0) if hi > lo else len(a) == 1
        if not (rises and abs(a[0] - lo) <= tol and abs(a[-1] - hi) <= tol):
            raise InputError(
                where, "error_map", f"axis {name} {a.tolist()} does not span the domain's [{lo:g}, {hi:g}]"
            )
    if vals.shape != (n,) or np.any(vals[np.isfinite(vals)] < 0):
        raise InputError(where, "error_map", f"{vals.shape[0]} node errors do not match its axes ({n} nodes)")
    if not safety >= SAFETY:
        raise InputError(where, "error_map", f"safety {safety:g} is below {SAFETY:g}: not a map this code wrote")
    for k in kinks:
        on = len(k) == len(axes) and all(np.min(np.abs(a - x)) <= 1e-9 * max(1.0, abs(x)) for a, x in zip(axes, k))
        if not on:
            raise InputError(where, "error_map", f"kink {k.tolist()} is not a node of the map")


def estimate(emap: dict, gen, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """[N] the map's estimate at points (w, mu): SAFETY x the worst error at the corners of the cell
    of their tones' radii, biases and mu (nan off the map or beside a node without a reference,
    inf beside a kink)."""
    axes = [np.asarray(a, dtype=float) for a in emap["axes"]]
    vals = node_errors(emap).reshape([len(a) for a in axes])
    coords = invariants(gen, w) + [np.atleast_2d(mu)[:, k] for k in range(np.atleast_2d(mu).shape[1])]
    return estimate_on_grid(axes, vals, coords, emap.get("kinks", []), float(emap.get("safety", SAFETY)))
