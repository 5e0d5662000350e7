"""The paper's grid with Omega unknown (issue 15):
python bench/estimator_grid.py SOLUTION_DIR [--T 60] [--dt 0.01] [--lqr-q Q[,Q...]] [--tag TAG]

Every feasible cell of the default grid (the model's axes within the Solution's region) runs in
ONE batch, in five groups measured the same way: Omega known; Omega estimated from the middle
of the Solution's range; from a guess 50 % above each cell's Omega; and both guesses again with
noise of 1e-3 m on the measured w1. Plus the floor's cell (2.25, 0.75) from Omega_hat(0) = 1.0.
Per group: the share of cells whose estimate converges (|Omega_hat - Omega| < 1e-3 from some
time to the end), the median over cells of mean_abs_error_last (the headline error's mean |e|
over the last third) and the share diverged. Writes bench/results/estimator_grid_<date><TAG>.json.
"""

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from regsym.closed_loop.estimator import FrequencyEstimator  # noqa: E402
from regsym.closed_loop.grid.cells import orbit_feasible  # noqa: E402
from regsym.closed_loop.grid.run import headline_error, one_tone_axes  # noqa: E402
from regsym.closed_loop.simulate import LQR_Q, LQR_R, lqr_gain, solution_feedforward  # noqa: E402
from regsym.closed_loop.simulate_estimated import omega_range, simulate_estimated  # noqa: E402
from regsym.fsutil import write_bytes_atomically  # noqa: E402
from regsym.solution.loader import load_solution  # noqa: E402
from regsym.symbolic.generated import error_names  # noqa: E402

NOISE = 1e-3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("solution")
    ap.add_argument("--T", type=float, default=60.0)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--lqr-q", default=None, help="LQR state weights: one number or one per state, comma-separated")
    ap.add_argument("--tag", default="", help="appended to the result file's name")
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    sol = load_solution(args.solution)
    gen = sol.gen
    lo, hi = omega_range(sol, args.solution)
    axes = one_tone_axes(gen, sol)
    cells = [(a, b) for b in axes["Omega"].values() for a in axes["w1"].values()]
    feas = [c for c in cells if orbit_feasible(sol, np.array([c[0], 0.0]), np.array([c[1]]))]
    n = len(feas)
    w0 = np.array([[a, 0.0] for a, _ in feas])
    om = np.array([b for _, b in feas])
    middle = (lo + hi) / 2
    groups = [
        ("known", True, om, 0.0),
        ("middle", False, np.full(n, middle), 0.0),
        ("50% above", False, 1.5 * om, 0.0),
        ("middle, noise 1e-3 m", False, np.full(n, middle), NOISE),
        ("50% above, noise 1e-3 m", False, 1.5 * om, NOISE),
    ]
    W = np.concatenate([w0] * len(groups) + [[[2.25, 0.0]]])
    MU = np.concatenate([om] * len(groups) + [[0.75]])[:, None]
    known = np.concatenate([np.full(n, g[1]) for g in groups] + [[False]])
    om0 = np.concatenate([g[2] for g in groups] + [[1.0]])
    noise = np.concatenate([np.full(n, g[3]) for g in groups] + [[0.0]])
    q = None if args.lqr_q is None else [float(v) for v in args.lqr_q.split(",")]
    q = LQR_Q if q is None else (q[0] if len(q) == 1 else q)
    L = lqr_gain(gen, q=q)
    t1 = time.perf_counter()
    res = simulate_estimated(
        gen,
        solution_feedforward(sol),
        L.K,
        W,
        MU,
        omega_range=(lo, hi),
        estimator=FrequencyEstimator(),
        omega0=om0,
        noise=noise,
        known=known,
        T=args.T,
        dt=args.dt,
    )
    t_sim = time.perf_counter() - t1
    names = error_names(gen.meta)
    head = headline_error(gen.meta)
    j = names.index(head)
    out = {
        "solution": args.solution,
        "model": gen.name,
        "T": args.T,
        "dt": args.dt,
        "cells": len(cells),
        "feasible": n,
        "omega_range": [lo, hi],
        "error": head,
        "rows": len(W),
        "lqr": {
            "q": q,
            "r": LQR_R,
            "slowest_closed_loop_eigenvalue_real": float(np.real(L.closed_loop_eigenvalues).max()),
        },
        "validity": "not checked: every feasible cell is run, as grid --allow-invalid does",
        "seconds": {"simulation": t_sim, "total": time.perf_counter() - t0},
        "groups": {},
    }
    for g, (name, _, _guess, sigma) in enumerate(groups):
        sl = slice(g * n, (g + 1) * n)
        last = res.mean_abs_error_last[sl, j]
        ok = np.isfinite(last)
        tc = res.t_converged[sl]
        out["groups"][name] = {
            "noise": sigma,
            "share_converged": float(np.mean(np.isfinite(tc))),
            "median_t_converged": float(np.nanmedian(tc)) if np.isfinite(tc).any() else None,
            "max_t_converged": float(np.nanmax(tc)) if np.isfinite(tc).any() else None,
            "median_mean_abs_error_last": float(np.median(last[ok])) if ok.any() else None,
            "mean_mean_abs_error_last": float(np.mean(last[ok])) if ok.any() else None,
            "share_diverged": float(np.mean(res.diverged[sl])),
            "cells_clamped": int(np.sum(res.time_clamped[sl] > 0)),
            "not_converged": [list(feas[k]) for k in np.nonzero(~np.isfinite(tc))[0]][:20],
            "diverged": [list(feas[k]) for k in np.nonzero(res.diverged[sl])[0]][:20],
        }
    known_med = out["groups"]["known"]["median_mean_abs_error_last"]
    for v in out["groups"].values():
        m = v["median_mean_abs_error_last"]
        v["ratio_to_known"] = m / known_med if m is not None and known_med else None
    k = len(W) - 1
    out["floor_cell"] = {
        "w1": 2.25,
        "Omega": 0.75,
        "omega0": 1.0,
        "omega_error_final": float(abs(res.omega_final[k] - 0.75)),
        "t_converged": None if np.isnan(res.t_converged[k]) else float(res.t_converged[k]),
        "mean_abs_error_last": float(res.mean_abs_error_last[k, j]),
        "diverged": bool(res.diverged[k]),
    }
    path = ROOT / "bench" / "results" / f"estimator_grid_{datetime.date.today().isoformat()}{args.tag}.json"
    write_bytes_atomically(path, (json.dumps(out, indent=2) + "\n").encode())
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
