"""The end of a training: the network measured against orbit collocation on the error map's grid
(:func:`validate`; several tones: torus collocation on a grid of tori, :mod:`regsym.solution.torus_map`),
the verdict, and the ranking of candidate networks by their coarse maps."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from ...errors import InputError
from .. import accuracy, torus_map
from ..accuracy import KINK_LIMIT, error_map
from .config import Validation
from .solution import PINNSolution


@contextmanager
def one_thread() -> Iterator[None]:
    """torch and NumPy's BLAS on one thread within the block, the caller's counts restored after.
    The validation is many small operations (orbit collocation's Newton steps and SVDs, its trims,
    the network on 96 or 8192 phases of an orbit), where a second thread beside busy processes
    only waits for a core. torch on one thread: quiet the same (12.0-12.8 s against 12.0-12.1 s
    for the default helicopter network's map), beside two busy processes twice as fast (47-83 s
    against 124-146 s; 2026-12-24). BLAS on one thread too (threadpoolctl): quiet 14.2 s against
    17.2 s, beside two busy processes 19-24 s against 65-80 s (two runs each, 2026-12-25)."""
    import torch
    from threadpoolctl import threadpool_limits

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(n)


def refine_kept(sol: PINNSolution, validation: Validation, progress=None) -> None:
    """The kept candidate's map refined (validated again with the refinement; within the training's
    :func:`regsym.solution.accuracy.cached_references` its coarse nodes' collocation is not
    repeated). The verdict and the node counts are the coarse grid's, so they do not change."""
    budget = validation.max_nodes if sol.gen.one_tone else validation.max_torus_nodes
    if validation.enabled and budget > 0 and "error_map" in sol.metrics:
        t = sol.metrics["validation"]["seconds"]
        validate(sol, validation, progress)
        sol.metrics["validation"]["seconds"] += t


def validate(sol: PINNSolution, validation: Validation, progress=None, refine: bool = True) -> str:
    """Measure the trained network against orbit collocation on the error-map grid of the
    ``validation`` section and store the map and its summary in ``sol.metrics`` (``error_map``,
    ``validation``); returns the status. With ``refine`` false the map stays on the coarse grid
    (the verdict and the counts are the coarse grid's either way)."""
    t = time.perf_counter()
    maps = accuracy if sol.gen.one_tone else torus_map
    try:
        with one_thread():
            emap = map_of(sol, validation, refine)
    except InputError as exc:  # e.g. an exosystem without circular orbits: no reference
        sol.metrics["validation"] = {"status": "not validated", "reason": str(exc)}
        return "not validated"
    # the verdict and the counts on the coarse grid's nodes, the same for every candidate of one
    # config (the refinement adds nodes where a network straddles tol: counting them would rank
    # networks on different nodes); the worst over every node
    every = maps.all_node_errors(emap)
    node = maps.node_errors(emap)[maps.base_nodes(emap)]
    have = np.isfinite(node)
    within = have & (node <= validation.tol)
    status = "ok" if have.any() and within.sum() >= validation.min_share * have.sum() else "above tolerance"
    sol.metrics["error_map"] = emap
    sol.metrics["validation"] = {
        "status": status,
        "tol": validation.tol,
        "nodes": int(node.size),
        "nodes_with_reference": int(have.sum()),
        "nodes_within_tol": int(within.sum()),
        "worst": float(np.nanmax(every)) if np.isfinite(every).any() else None,
        "worst_by_name": emap["worst_by_name"],
        "refined": emap["refined"],
        "kinks": len(emap["kinks"]),
        "kink_indicator_max": emap["kink_indicator_max"],
        "seconds": time.perf_counter() - t,
    }
    if progress is not None:
        progress(
            {"phase": "validation", **{k: v for k, v in sol.metrics["validation"].items() if k != "worst_by_name"}}
        )
    return status


def map_of(sol: PINNSolution, validation: Validation, refine: bool) -> dict:
    """The error map of ``validation``'s grid: (r, mu) nodes for one tone, tori for several (call
    it within :func:`one_thread`, as :func:`validate` does)."""
    a = sol.arrays
    if sol.gen.one_tone:
        return error_map(
            sol,
            float(a["radius"]),
            a["mu_lo"],
            a["mu_hi"],
            validation.n_radius,
            validation.n_mu,
            refine_tol=validation.tol if refine else None,
            max_nodes=validation.max_nodes,
            kink_limit=KINK_LIMIT,
        )
    return torus_map.error_map(  # several tones: nodes on tori (each tone's radius, each bias, each parameter)
        sol,
        a["radius"],
        a["bias_lo"],
        a["bias_hi"],
        a["mu_lo"],
        a["mu_hi"],
        validation.n_torus,
        refine_tol=validation.tol if refine else None,
        max_nodes=validation.max_torus_nodes,
        kink_limit=KINK_LIMIT,
    )


def all_within(sol: PINNSolution) -> bool:
    v = sol.metrics.get("validation", {})
    return v.get("nodes_with_reference", 0) > 0 and v.get("nodes_within_tol") == v.get("nodes_with_reference")


def better(a: PINNSolution, b: PINNSolution) -> bool:
    """Whether a's error map is better than b's: more nodes within tol, then a smaller worst node."""

    def rank(sol):
        v = sol.metrics.get("validation", {})
        worst = v.get("worst")
        return v.get("nodes_within_tol", -1), -(np.inf if worst is None else worst)

    return rank(a) > rank(b)
