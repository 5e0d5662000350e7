"""A reference grid's cells without a feasible steady state, given the best bounded trajectory
(:func:`regsym.solution.baseline.bounded.solve_bounded`) and simulated in the grid's closed loop,
instead of no value."""

from __future__ import annotations

import time

import numpy as np

from ...errors import NumericalError
from ...solution.baseline.bounded import solve_bounded
from ...solution.feedforward import FunctionFeedforward
from ...symbolic.generated import Generated
from .config import GridConfig


def clipped_feedforward(ff, gen: Generated, sols: list):
    """A row-aligned feedforward whose inputs are clipped to each row's bounds (``config.bounds``
    of its BoundedOrbitSolution), as :meth:`BoundedOrbitSolution.tensor_jet` clips them."""
    import torch

    m = len(gen.meta["inputs"])
    lo, hi = np.full((len(sols), m), -np.inf), np.full((len(sols), m), np.inf)
    for b, s in enumerate(sols):
        for name, (a, z) in s.config["bounds"].items():
            if name in gen.meta["inputs"]:
                k = gen.meta["inputs"].index(name)
                lo[b, k] = -np.inf if a is None else a
                hi[b, k] = np.inf if z is None else z
    LO, HI = torch.as_tensor(lo), torch.as_tensor(hi)

    def out(w, mu):
        pi, c = ff(w, mu)
        return pi, torch.maximum(torch.minimum(c, HI), LO)

    return FunctionFeedforward(out, row_aligned=True)


def fill_bounded_cells(gen: Generated, result: dict, cfg: GridConfig, progress=None) -> dict:
    """Give the cells of a reference grid (``reference="orbit"``) that have no feasible steady
    state the best bounded trajectory (:func:`solve_bounded`) instead of no value: each is
    simulated in closed loop like the others (one batch, the grid's stabiliser and horizon), its row records the
    closed loop's errors, ``bounded: true`` and the trajectory's own ``achievable_<error>``; the
    summary gets ``bounded`` (how many of those cells got a finite error, their median)."""
    from ...closed_loop.grid.run import simulate_in_grid_loop, stacked_orbit_feedforward

    t0 = time.perf_counter()
    cells, s = result["cells"], result["summary"]
    head, col = s["error"], s["column"]
    names = s["error_names"]
    for c in cells:
        c.update({"bounded": False, f"achievable_{head}": None})
    todo = [i for i, c in enumerate(cells) if not c["feasible"]]
    sols, rows, failed = [], [], {}
    for n, i in enumerate(todo):
        c = cells[i]
        try:
            sols.append(solve_bounded(gen, radius=c["w1"], mu={"Omega": c["Omega"]}))
            rows.append(i)
        except NumericalError as exc:
            failed[i] = str(exc)
        if progress is not None:
            progress({"phase": "bounded", "cell": n + 1, "of": len(todo)})
    for i, why in failed.items():
        cells[i]["reason"] = f"no feasible steady state, and no bounded trajectory: {why}"
    res = None
    if sols:
        ff = clipped_feedforward(stacked_orbit_feedforward(gen, sols), gen, sols)
        w0 = np.array([[cells[i]["w1"], 0.0] for i in rows])
        mu = np.array([[cells[i]["Omega"]] for i in rows])
        res = simulate_in_grid_loop(gen, ff, w0, mu, cfg.sim, cfg.lqr, cfg.stabilizer)
    for k, (i, sol) in enumerate(zip(rows, sols)):
        assert res is not None  # simulated: there are sols
        c = cells[i]
        ach = sol.metrics["achievable_error"]["mean_abs"]
        c["bounded"] = True
        c[f"achievable_{head}"] = max(ach.values()) if head == "worst" else ach[head]
        c["diverged"], c["t_end"], c["reason"] = (
            bool(res.diverged[k]),
            float(res.t_end[k]),
            (res.reason[k] or "no feasible steady state: the best bounded trajectory"),
        )
        if not res.diverged[k]:
            for j, n in enumerate(names):
                c[f"mean_abs_{n}"] = float(res.mean_abs_error[k, j])
                c[f"max_abs_{n}"] = float(res.max_abs_error[k, j])
            if head == "worst":
                c[col], c["max_abs_worst"] = float(res.mean_abs_error[k].max()), float(res.max_abs_error[k].max())
    got = [cells[i][col] for i in rows if cells[i][col] is not None]
    ach = [cells[i][f"achievable_{head}"] for i in rows]
    s["bounded"] = {
        "infeasible_cells": len(todo),
        "solved": len(rows),
        "finite_error": len(got),
        "median": float(np.median(got)) if got else None,
        "median_achievable": float(np.median(ach)) if ach else None,
        "diverged": int(sum(cells[i]["diverged"] for i in rows)),
        "failed": len(failed),
        "seconds": time.perf_counter() - t0,
        "note": "cells without a feasible steady state, given the best bounded periodic trajectory "
        "(regsym.solution.baseline.bounded); their errors are not zero and are not in median/mean/max",
    }
    return result
