"""Accuracy of a Solution on what a controller uses: every state and input, by name.

The error of a name at a point is ``|value - reference| / max(1, |reference|)``: absolute
for small quantities (angles, rates), relative for large ones (thrusts). The reference is
orbit collocation (``regsym.solution.baseline.orbit``), an independent solver of the same equations,
on orbits (r, mu) spread over the domain; at r = 0 it is the trim.

An *error map* is the measured worst error on a grid of (r, mu) nodes. It is stored in a
Solution's ``solution.json`` and gives each point an error estimate: the largest error at the
corners of the grid cell the point lies in, times a safety factor. A node whose reference
could not be computed (no steady state there, or not converged) has an unknown error, so
points next to it get no estimate and are reported as such.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from ..errors import InputError, NumericalError
from . import map_cells
from .protocol import Solution, steady_state
from .steady import cached_trims, orbit_w, trim

SAFETY = 2.0  # estimate = SAFETY * max error at the enclosing cell's corners (docs/pinn.md: why 2)
KINK_LIMIT = 1e4  # a jet whose kink indicator exceeds this on a node's orbit: the node's error is unknown
KINK_PHASES = 8192  # phases of each node's orbit the indicator samples (spacing 7.7e-4 rad)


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


_REFERENCES: dict | None = None  # within cached_references(): orbit key -> (w, mu, ref) or the NumericalError


@contextmanager
def cached_references() -> Iterator[None]:
    """Within the block, :func:`reference_on_orbit` computes each orbit's reference once (keyed by the
    generated code's hash, the formulation, the orbit, the phases and the anchor; a failure is kept
    and raised again): a training validates several candidate networks on the same nodes, and the
    collocation, not the network, is what the validation spends its time on; the trims the
    collocations start from are solved once per mu too (:func:`regsym.solution.steady.cached_trims`).
    Outside such a block nothing is kept (a later call sees any change to the solver)."""
    global _REFERENCES
    outer = _REFERENCES
    if outer is None:
        _REFERENCES = {}
    try:
        with cached_trims():
            yield
    finally:
        _REFERENCES = outer


def reference_on_orbit(gen, form: str, radius: float, mu: np.ndarray, n_phase: int = 96, anchor: str = "refuse"):
    """(w, mu, steady state by name) of orbit collocation on |w| = radius; the trim at radius 0.
    Raises NumericalError where no reference steady state is found, or where it is not unique
    and ``anchor`` is "refuse" (regsym.solution.solvability). Within :func:`cached_references`, computed once
    per orbit."""
    key = (
        "orbit",
        gen.code_hash,
        form,
        float(radius),
        tuple(np.atleast_1d(mu).astype(float).tolist()),
        n_phase,
        anchor,
    )
    return cached_reference(key, lambda: _reference_on_orbit(gen, form, radius, mu, n_phase, anchor))


def cached_reference(key: tuple, compute):
    """``compute()`` -> (w, mu, steady state by name), once per ``key`` within
    :func:`cached_references` (its NumericalError kept and raised again), copies returned; outside
    such a block computed every time."""
    if _REFERENCES is None:
        return compute()
    if key not in _REFERENCES:
        try:
            _REFERENCES[key] = compute()
        except NumericalError as exc:
            _REFERENCES[key] = exc
    got = _REFERENCES[key]
    if isinstance(got, NumericalError):
        raise got
    w, m, ref = got
    return w.copy(), m.copy(), {k: np.array(v, copy=True) for k, v in ref.items()}


def _reference_on_orbit(gen, form: str, radius: float, mu: np.ndarray, n_phase: int, anchor: str):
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
    return with_errors(entry, sol, w, m, ref)


def with_errors(entry: dict, sol: Solution, w, m, ref: dict) -> dict:
    """``entry`` with the Solution's errors at the points (w, m) against ``ref`` (by name): "error"
    {name: max}, "worst" and "where" (the worst name and its point)."""
    names = steady_state_names(sol)
    err = scaled_errors(steady_state(sol, w, m, validity=False), ref, names)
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
    sol: Solution,
    radius: float,
    mu_lo,
    mu_hi,
    n_radius: int = 8,
    n_mu: int = 8,
    n_phase: int = 96,
    progress=None,
    *,
    refine_tol: float | None = None,
    max_nodes: int = 0,
    kink_limit: float | None = None,
) -> dict:
    """Worst error over all names at the nodes r in {0, R/n, ..., R} x the mu grid; with
    ``refine_tol`` and ``max_nodes`` > the base grid's nodes, the grid's cells are cut where that
    makes the estimate local (:func:`regsym.solution.map_cells.refine`) until no cell asks for it
    or the next cut would pass ``max_nodes``. With ``kink_limit``, each node's orbit is also
    checked for a kink (:func:`kink_indicator`): a node above the limit is listed in ``kinks`` and
    its error counts as infinite (:func:`estimate`).

    The map holds the coarse grid as a tensor (``radii``, ``mu_axes``, ``worst``: the same nodes
    for every network of one config), every measured node (``nodes``: [r, mu..., worst]) and the
    cells the estimate uses (``leaves``: [[lo, hi] per axis])."""
    axes = [[radius * k / n_radius for k in range(n_radius + 1)]] + [a.tolist() for a in _mu_axes(mu_lo, mu_hi, n_mu)]
    nodes: dict[tuple, dict] = {}  # node coordinates -> its orbit_error entry
    values: dict[tuple, float | None] = {}  # node coordinates -> its worst error (None: no reference)

    def measure(keys):
        for key in keys:
            if key not in nodes:
                nodes[key] = orbit_error(sol, key[0], np.array(key[1:]), n_phase)
                if kink_limit is not None and key[0] > 0:
                    nodes[key]["kink"] = kink_indicator(sol, key[0], np.array(key[1:]))
                values[key] = None if nodes[key]["error"] is None else float(nodes[key]["worst"])
                if progress is not None:
                    progress(nodes[key])

    base_keys = list(itertools.product(*axes))
    measure(base_keys)
    leaves, rounds = map_cells.coarse_leaves(axes), 0
    if refine_tol is not None and max_nodes > len(nodes):
        spans = [a[-1] - a[0] for a in axes]
        leaves, rounds = map_cells.refine(leaves, values, measure, refine_tol / SAFETY, max_nodes, spans)
    vals = np.array([np.nan if values[k] is None else values[k] for k in base_keys], dtype=float)
    vals = vals.reshape(len(axes[0]), -1)
    names_by_key = {k: (nodes[k]["where"]["name"] if nodes[k]["error"] is not None else "") for k in base_keys}
    worst_name = [[names_by_key[(r, *m)] for m in itertools.product(*axes[1:])] for r in axes[0]]
    names = steady_state_names(sol)
    every = list(nodes)
    return {
        "radii": axes[0],
        "mu_axes": axes[1:],
        "worst": [[None if not np.isfinite(v) else float(v) for v in row] for row in vals],
        "worst_name": worst_name,
        "nodes": [[*k, values[k]] for k in every],
        "leaves": [[list(p) for p in leaf] for leaf in leaves],
        "safety": SAFETY,
        "n_phase": n_phase,
        "worst_by_name": summarize([nodes[k] for k in every], names)["worst"],
        "refined": {
            "base_nodes": len(base_keys),
            "nodes": len(every),
            "rounds": rounds,
            "leaves": len(leaves),
            "base_axes": [list(a) for a in axes],
        },
        **(
            {
                "kink_limit": kink_limit,
                "kink_indicator_max": max((nodes[k].get("kink", 0.0) for k in every), default=0.0),
                "kinks": [list(k) for k in every if nodes[k].get("kink", 0.0) > kink_limit],
            }
            if kink_limit is not None
            else {}
        ),
        "metric": "max over states and inputs of |v - ref| / max(1, |ref|), ref = orbit collocation",
    }


def kink_indicator(sol: Solution, radius: float, mu, n_phase: int = KINK_PHASES) -> float:
    """How far from smooth the Solution's L_s sigma is along the orbit |w| = radius at mu: over
    every unknown, the largest |second difference| along ``n_phase`` phases over its median (0 where
    the largest is at round-off). A smooth jet sampled finely gives tens to a few thousand (the
    default helicopter network: at most 1749 over its 42 coarse nodes); the near-step units of the
    LM without weight decay, slivers of phase a few 1e-5 wide that no node's 96 phases see, gave
    1.3e7. inf where the jet is not finite."""
    th = 2 * np.pi * (np.arange(n_phase) + 0.5) / n_phase
    w = orbit_w(radius, th)
    m = np.repeat(np.atleast_1d(np.asarray(mu, dtype=float))[None], n_phase, 0)
    d1 = np.asarray(sol.jet(w, m)[1], dtype=float)
    if not np.all(np.isfinite(d1)):
        return float("inf")
    return kink_ratio(np.abs(np.roll(d1, -1, axis=0) - 2 * d1 + np.roll(d1, 1, axis=0)), d1)


def kink_ratio(dd: np.ndarray, d1: np.ndarray) -> float:
    """Over every unknown (columns), the largest |second difference| ``dd`` over its median, 0
    where the largest is at round-off (1e-12 of the jet ``d1``'s size)."""
    top, med = dd.max(axis=0), np.median(dd, axis=0)
    floor = 1e-12 * np.maximum(1.0, np.abs(d1).max(axis=0))
    ratio = np.where(top <= floor, 0.0, top / np.maximum(med, floor))
    return float(ratio.max(initial=0.0))


def measure_and_refine(axes: list[list[float]], nodes: dict, measure, refine_tol, max_nodes: int):
    """Measure every node of the tensor grid ``axes`` (``measure()`` fills ``nodes`` for the keys it
    lacks), then, with ``refine_tol``, add the axis values :func:`refinements` asks for (``axes``
    grows in place) and measure again until none is asked or ``max_nodes`` would be passed;
    returns (the base grid's node count, the rounds, the base axes)."""
    measure()
    base, rounds = len(nodes), 0
    base_axes = [list(a) for a in axes]
    while refine_tol is not None and max_nodes > len(nodes):
        picks = refinements(axes, node_values(axes, nodes), refine_tol / SAFETY, max_nodes)
        if not picks:
            break
        for d, x in picks:
            axes[d] = sorted(set(axes[d]) | {x})
        measure()
        rounds += 1
    return base, rounds, base_axes


def node_values(axes: list[list[float]], nodes: dict) -> np.ndarray:
    """The worst error at every node of the tensor grid ``axes`` [len(a) for a in axes], nan where
    the node has no reference."""
    vals = [np.nan if nodes[k]["error"] is None else float(nodes[k]["worst"]) for k in itertools.product(*axes)]
    return np.array(vals, dtype=float).reshape([len(a) for a in axes])


def refinements(axes: list[list[float]], vals: np.ndarray, limit: float, max_nodes: int) -> list[tuple[int, float]]:
    """New axis values (axis, value) that make a tensor map's estimate local where it is not (the
    torus map's; the one-tone map cuts cells alone, :mod:`regsym.solution.map_cells`).

    A point's estimate is SAFETY x the largest error at its cell's corners, so a cell whose worst
    corner is above ``limit`` (tol / SAFETY) refuses every point in it, even where its other
    corners say the network is accurate. Such a cell (at least one corner within ``limit``, one
    above or unknown) is split at its midpoint along the axis where its corners disagree most
    (:func:`regsym.solution.map_cells.split_axis`). Split first the cells whose best corner is
    smallest (the likeliest to be certified), while the grid stays within ``max_nodes``; a split
    adds a whole row of the tensor grid. An axis of one value (a parameter or bias fixed by its
    range) is a cell of one node along it, never split."""
    dims = [len(a) for a in axes]
    logv = np.log10(np.where(np.isfinite(vals), np.maximum(vals, 1e-300), np.inf)).reshape(dims)
    spans = [a[-1] - a[0] for a in axes]
    wanted = []
    for cell in itertools.product(*[range(max(n - 1, 1)) for n in dims]):
        block = logv[tuple(slice(i, i + 2) for i in cell)]
        lo, hi = float(block.min()), float(block.max())
        if hi <= np.log10(limit) or lo > np.log10(limit):
            continue
        widths = [axes[d][cell[d] + 1] - axes[d][cell[d]] if dims[d] > 1 else 0.0 for d in range(len(dims))]
        d = map_cells.split_axis(block, widths, spans)
        if d is None:
            continue
        wanted.append((lo, d, 0.5 * (axes[d][cell[d]] + axes[d][cell[d] + 1])))
    picks: list[tuple[int, float]] = []
    sizes = list(dims)
    for _, d, x in sorted(wanted):
        if (d, x) in picks:
            continue
        grown = list(sizes)
        grown[d] += 1
        if int(np.prod(grown)) > max_nodes:
            continue
        picks.append((d, x))
        sizes = grown
    return picks


def base_nodes(emap: dict) -> np.ndarray:
    """[radii, mu nodes] bool: the nodes of the coarse grid the map was refined from (all of them
    in a map that was not refined): the same nodes for every network of one validation config."""
    axes = [emap["radii"], *emap["mu_axes"]]
    base = emap.get("refined", {}).get("base_axes", axes)
    on = [np.isin(np.asarray(a, dtype=float), np.asarray(b, dtype=float)) for a, b in zip(axes, base)]
    mask = on[0][:, None] & np.array([all(p) for p in itertools.product(*on[1:])], dtype=bool)[None, :]
    return mask


def node_errors(emap: dict) -> np.ndarray:
    """The map's node errors [radii, mu nodes] as floats, nan where a node has no reference (the
    coarse grid's, in a map with cells)."""
    return np.array([[np.nan if v is None else float(v) for v in row] for row in emap["worst"]], dtype=float)


def all_node_errors(emap: dict) -> np.ndarray:
    """[n] every measured node's error (the cells' nodes too), nan where a node has no reference."""
    if "nodes" not in emap:
        return node_errors(emap).ravel()
    return np.array([np.nan if n[-1] is None else float(n[-1]) for n in emap["nodes"]], dtype=float)


def map_cells_of(emap: dict) -> tuple[list, dict, set]:
    """(leaves, {node: error or None}, kink nodes) of a map with cells, as :mod:`map_cells` takes them."""
    leaves = [tuple((float(lo), float(hi)) for lo, hi in leaf) for leaf in emap["leaves"]]
    values = {tuple(float(v) for v in n[:-1]): (None if n[-1] is None else float(n[-1])) for n in emap["nodes"]}
    kinks = {tuple(float(v) for v in k) for k in emap.get("kinks", [])}
    return leaves, values, kinks


def check_error_map(emap, where) -> None:
    """Refuse an error map whose shape does not match its axes (a hand-edited or truncated file)."""
    try:
        shape = (len(emap["radii"]), int(np.prod([len(a) for a in emap["mu_axes"]])))
        vals = node_errors(emap)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(where, "error_map", f"malformed ({exc})") from None
    if vals.shape != shape or np.any(vals[np.isfinite(vals)] < 0) or not np.all(np.diff(emap["radii"]) > 0):
        raise InputError(where, "error_map", f"shape {vals.shape} does not match its axes {shape}")
    safety = emap.get("safety", SAFETY)
    if not (isinstance(safety, (int, float)) and not isinstance(safety, bool) and safety >= SAFETY):
        raise InputError(where, "error_map", f"safety {safety!r} is below {SAFETY:g}: not a map this code wrote")
    if "leaves" in emap:
        d = 1 + len(emap["mu_axes"])
        try:
            if any(len(n) != d + 1 or (n[-1] is not None and not n[-1] >= 0) for n in emap["nodes"]):
                raise ValueError("a node is not [r, mu..., error >= 0 or null]")
            leaves, values, _ = map_cells_of(emap)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(where, "error_map", f"malformed cells ({exc})") from None
        wrong = map_cells.check(leaves, values, [emap["radii"], *emap["mu_axes"]])
        if wrong:
            raise InputError(where, "error_map", wrong)


def estimate(emap: dict, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """[N] error estimate at points (w, mu): SAFETY x the largest node error at the corners of the
    enclosing (r, mu) cell (the map's ``leaves``, or its tensor grid in a map saved without them);
    nan where a corner has no reference or the point is off the map, inf where a corner's orbit has
    a kink (the map's ``kinks``)."""
    r = np.hypot(w[:, 0], w[:, 1])
    if "leaves" in emap:
        leaves, values, kinks = map_cells_of(emap)
        coords = np.column_stack([r, np.asarray(mu, dtype=float).reshape(len(r), len(emap["mu_axes"]))])
        return map_cells.estimate(leaves, values, kinks, coords, float(emap.get("safety", SAFETY)))
    radii = np.asarray(emap["radii"], dtype=float)
    axes = [np.asarray(a, dtype=float) for a in emap["mu_axes"]]
    vals = node_errors(emap).reshape([len(radii)] + [len(a) for a in axes])
    coords = [r] + [mu[:, k] for k in range(len(axes))]
    return estimate_on_grid([radii] + axes, vals, coords, emap.get("kinks", []), float(emap.get("safety", SAFETY)))


def estimate_on_grid(grids: list[np.ndarray], vals: np.ndarray, coords: list[np.ndarray], kinks, safety) -> np.ndarray:
    """[N] ``safety`` x the largest node error (``vals``, shaped by the tensor grid ``grids``) at the
    corners of the cell holding each point (``coords``: one array per axis); nan where a corner has
    no reference or the point is off the grid, inf where a corner is one of ``kinks``."""
    vals = np.array(vals, dtype=float)
    n = len(coords[0])
    corner_idx = []
    inside = np.ones(n, dtype=bool)
    for x, g in zip(coords, grids):
        tol = 1e-12 * max(1.0, float(np.abs(g).max()))
        inside &= (x >= g[0] - tol) & (x <= g[-1] + tol)
        if len(g) == 1:
            corner_idx.append([np.zeros(len(x), dtype=int)])
            continue
        i = np.clip(np.searchsorted(g, x, side="right") - 1, 0, len(g) - 2)
        corner_idx.append([i, i + 1])
    for node in kinks:  # a kink on a node's orbit: its error is unknown, and large
        at = [int(np.argmin(np.abs(g - x))) for g, x in zip(grids, node)]
        vals[tuple(at)] = np.inf
    out = np.full(n, -np.inf)
    for combo in itertools.product(*corner_idx):
        v = vals[tuple(combo)]
        out = np.where(np.isnan(v) | np.isnan(out), np.nan, np.maximum(out, v))
    out = safety * out
    out[~inside] = np.nan
    return out
