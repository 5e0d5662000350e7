"""The one-tone error map's cells: boxes in (r, mu) split where the estimate is not local.

The coarse grid's cells are the first boxes (leaves). A leaf whose nodes straddle the limit
(tol / SAFETY: at least one within it, one above it or without a reference) refuses every point
in it, however accurate the network is at its other nodes: a steep rise towards a singular band,
a node without a steady state beside nodes with one. Such a leaf is cut in two at its midpoint
along the axis where its corners disagree most, which adds the nodes of the cut only (two in
(r, Omega)), not a row of a tensor grid: the budget of nodes goes where the estimate needs it.
Before the cuts, each coarse cell the limit certifies gets its centre measured, so that a rise
between its corners is seen. A point's estimate is SAFETY x the largest error at the nodes of the
leaf that holds it: its corners, its centre where measured, and the nodes a neighbour's cut left
on its faces (a point on a face shared by leaves takes the smallest of theirs).

Numerics only: the nodes' errors come from the caller (``measure``); the leaves and nodes are
plain lists and dicts, stored in the map as ``leaves`` and ``nodes``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

MIN_SPLIT = 1 / 64  # a cell is not split below this share of its axis' span

Leaf = tuple[tuple[float, float], ...]  # (lo, hi) along each axis; lo == hi on a fixed axis


def coarse_leaves(axes: list[list[float]]) -> list[Leaf]:
    """The cells of the tensor grid ``axes``; an axis of one value gives (v, v)."""
    per_axis = [list(zip(a[:-1], a[1:])) if len(a) > 1 else [(a[0], a[0])] for a in axes]
    return [tuple(c) for c in itertools.product(*per_axis)]


def corners(leaf: Leaf) -> list[tuple[float, ...]]:
    """The leaf's corner nodes (2 per axis of nonzero width, 1 on a fixed axis)."""
    return list(itertools.product(*[(lo, hi) if hi > lo else (lo,) for lo, hi in leaf]))


def split_axis(block: np.ndarray, widths: list[float], spans: list[float]) -> int | None:
    """The axis along which a cell whose corner values (log10, inf where unknown) are ``block``
    (one array axis per grid axis, of size 2, or 1 on a fixed axis) is best cut: the largest
    disagreement along an edge, unknown against known counting as infinite; None where no axis
    may be cut (fixed, or the cell already below MIN_SPLIT of the axis' span)."""
    spread = []
    for d in range(block.ndim):
        if block.shape[d] == 1 or widths[d] <= MIN_SPLIT * spans[d]:
            spread.append(-1.0)
            continue
        a, b = np.take(block, 0, axis=d), np.take(block, 1, axis=d)
        with np.errstate(invalid="ignore"):
            gap = np.where(np.isinf(a) | np.isinf(b), np.where(a == b, 0.0, np.inf), np.abs(a - b))
        spread.append(float(gap.max()))
    d = int(np.argmax(spread))
    return None if spread[d] < 0 else d


def leaf_members(leaves: list[Leaf], keys) -> np.ndarray:
    """[L, n] bool: which of the points ``keys`` (nodes, or [n, d] coordinates) lie in each closed
    leaf (for nodes: its corners, its centre, and nodes a neighbour's cut left on its faces)."""
    box = np.array(leaves, dtype=float)  # [L, d, 2]
    x = np.array(keys, dtype=float).reshape(len(keys), box.shape[1])
    scale = np.maximum(1.0, np.abs(box).max(axis=(0, 2)))
    lo, hi = box[:, None, :, 0] - 1e-12 * scale, box[:, None, :, 1] + 1e-12 * scale
    return np.all((x[None] >= lo) & (x[None] <= hi), axis=2)


def log_values(keys, values: dict) -> np.ndarray:
    """log10 of each node's error; inf where unknown (None, nan or inf)."""
    v = np.array([np.nan if values[k] is None else float(values[k]) for k in keys], dtype=float)
    return np.log10(np.where(np.isfinite(v), np.maximum(v, 1e-300), np.inf))


def refine(
    leaves: list[Leaf],
    values: dict,
    measure: Callable[[list[tuple[float, ...]]], None],
    limit: float,
    max_nodes: int,
    spans: list[float],
) -> tuple[list[Leaf], int]:
    """Cut leaves whose nodes straddle ``limit`` (along :func:`split_axis`), the leaves whose best
    node is smallest first (the likeliest to be certified), each at most once a round, while the
    nodes stay within ``max_nodes``; ``measure(keys)`` fills ``values`` for the new nodes. Rounds
    until no leaf asks for a cut or the budget is spent; returns (the leaves, the rounds).

    First each leaf whose nodes are all within ``limit`` gets its centre measured (while the budget
    allows): the error can rise between corners (on the default helicopter network, up to 1.7x its
    coarse cell's largest corner, 2026-12-24), and a leaf's value counts every node in it."""
    rounds = 0
    cut_at = np.log10(limit)
    probes = []
    for leaf in leaves:
        keys = corners(leaf)
        if len(keys) > 1 and float(log_values(keys, values).max()) <= cut_at:
            probes.append(tuple(0.5 * (lo + hi) for lo, hi in leaf))
    probes = [k for k in probes if k not in values][: max(0, max_nodes - len(values))]
    if probes:
        measure(probes)
    while len(values) < max_nodes:
        wanted = []
        keys = list(values)
        every = log_values(keys, values)
        members = leaf_members(leaves, keys)
        for i, leaf in enumerate(leaves):
            logv = every[members[i]]  # its corners and the nodes on its faces
            lo, hi = float(logv.min()), float(logv.max())
            if hi <= cut_at or lo > cut_at:
                continue
            shape = [2 if b > a else 1 for a, b in leaf]
            d = split_axis(log_values(corners(leaf), values).reshape(shape), [b - a for a, b in leaf], spans)
            if d is not None:
                wanted.append((lo, i, d))
        new_keys: set[tuple[float, ...]] = set()
        cuts: dict[int, int] = {}
        for _, i, d in sorted(wanted):
            lo, hi = leaves[i][d]
            mid = 0.5 * (lo + hi)
            halves = [leaves[i][:d] + (p,) + leaves[i][d + 1 :] for p in ((lo, mid), (mid, hi))]
            fresh = {k for k in corners(halves[0]) + corners(halves[1]) if k not in values} - new_keys
            if len(values) + len(new_keys) + len(fresh) > max_nodes:
                continue
            new_keys |= fresh
            cuts[i] = d
        if not cuts:
            break
        out: list[Leaf] = []
        for i, leaf in enumerate(leaves):
            if i not in cuts:
                out.append(leaf)
                continue
            d = cuts[i]
            lo, hi = leaf[d]
            mid = 0.5 * (lo + hi)
            out += [leaf[:d] + ((lo, mid),) + leaf[d + 1 :], leaf[:d] + ((mid, hi),) + leaf[d + 1 :]]
        leaves = out
        measure(sorted(new_keys))
        rounds += 1
    return leaves, rounds


def leaf_values(leaves: list[Leaf], values: dict, kinks: set) -> np.ndarray:
    """[L] the largest error at the nodes of each closed leaf (its corners, and nodes a neighbour's
    cut left on its faces): nan where one has no reference, inf where one is of ``kinks``."""
    keys = list(values)
    v = np.array([np.inf if k in kinks else (np.nan if values[k] is None else float(values[k])) for k in keys])
    members = leaf_members(leaves, keys)
    top = np.where(members, np.nan_to_num(v, nan=-np.inf, posinf=np.inf)[None], -np.inf).max(axis=1)
    return np.where((members & np.isnan(v)[None]).any(axis=1), np.nan, top)


def estimate(leaves: list[Leaf], values: dict, kinks: set, coords: np.ndarray, safety: float) -> np.ndarray:
    """[N] ``safety`` x the largest node error of the leaf holding each point (``coords`` [N, d];
    :func:`leaf_values`); a point on a face shared by leaves takes the smallest of theirs (it lies
    in each closed box, and each holds the face's nodes); nan where no leaf holds it (off the map)
    or every leaf holding it has a node without a reference."""
    corner_max = leaf_values(leaves, values, kinks)
    lv, unknown_leaf = np.nan_to_num(corner_max, nan=np.inf), np.isnan(corner_max)
    out = np.empty(len(coords))
    for s in range(0, len(coords), 2048):  # [block, L] at a time
        inside = leaf_members(leaves, coords[s : s + 2048]).T
        best = np.where(inside, lv[None], np.inf).min(axis=1)
        known = (inside & ~unknown_leaf[None]).any(axis=1)
        with np.errstate(over="ignore"):  # inf (a kink) times safety
            out[s : s + 2048] = np.where(known, safety * best, np.nan)
    return out


def check(leaves, nodes: dict, axes: list[list[float]]) -> str | None:
    """What is wrong with stored leaves (a hand-edited or truncated map), or None: each leaf a box
    inside the coarse grid's bounds with every corner a node, and the leaves' volume that of the
    grid (a leaf dropped would leave a gap)."""
    d = len(axes)
    total = 0.0
    for leaf in leaves:
        if len(leaf) != d or any(not (axes[k][0] <= lo <= hi <= axes[k][-1]) for k, (lo, hi) in enumerate(leaf)):
            return f"leaf {leaf} is not a box inside the grid"
        missing = [k for k in corners(leaf) if k not in nodes]
        if missing:
            return f"leaf {leaf} has corners without a node: {missing[:2]}"
        total += float(np.prod([hi - lo for lo, hi in leaf if hi > lo]))
    want = float(np.prod([a[-1] - a[0] for a in axes if len(a) > 1]))
    if abs(total - want) > 1e-9 * max(1.0, want):
        return f"the leaves cover {total:.6g} of the grid's {want:.6g}"
    return None
