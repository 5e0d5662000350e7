"""A PINN of an exosystem of several tones against an independent reference at random points.

Usage: python bench/pinn_tones.py PINN_DIR [--mus 12] [--points 100] [--order 7] [--out FILE.json]

At --mus parameter vectors drawn in the PINN's box (a scrambled Sobol sequence, seed 0), the
Taylor series of --order (another method: regsym's power series about w = 0, valid on the product
of the tones' discs and the biases' ranges with its own error estimate) is solved; at --points
points drawn in that product (seed 1) the PINN's every state and input is compared with it, where
the series' own estimate is below 1e-6 (elsewhere the point is counted, not compared). Printed and
saved: the share of the compared points where the PINN is within its tol, the share it calls
valid, and how many it calls valid where it is not within tol (the figure that must be 0).
"""

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.stats import qmc

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from regsym.solution.accuracy import scaled_errors, steady_state_names  # noqa: E402
from regsym.solution.baseline.taylor import solve_taylor  # noqa: E402
from regsym.solution.loader import load_solution  # noqa: E402
from regsym.solution.pinn.solution import PINNSolution  # noqa: E402
from regsym.solution.protocol import steady_state  # noqa: E402
from regsym.solution.steady import torus_w  # noqa: E402

REFERENCE_EST = 1e-6  # the series' own estimate below which its value is the reference


def main():
    ap = argparse.ArgumentParser(description="A several-tone PINN against Taylor series at random points")
    ap.add_argument("pinn")
    ap.add_argument("--mus", type=int, default=12)
    ap.add_argument("--points", type=int, default=100)
    ap.add_argument("--order", type=int, default=7)
    ap.add_argument("--out")
    args = ap.parse_args()
    sol = load_solution(args.pinn)
    if not isinstance(sol, PINNSolution) or sol.gen.one_tone:
        raise SystemExit(f"{args.pinn}: not a PINN of an exosystem of several tones")
    g = sol.gen
    dom = sol.domain
    names = steady_state_names(sol)
    lo, hi = sol.arrays["mu_lo"], sol.arrays["mu_hi"]
    with warnings.catch_warnings():  # not a power of 2
        warnings.simplefilter("ignore", UserWarning)
        sobol = qmc.Sobol(len(lo), scramble=True, seed=0)  # pyright: ignore[reportCallIssue]
        mus = lo + sobol.random(args.mus) * (hi - lo)
    rng = np.random.default_rng(1)
    rows, t0 = [], time.perf_counter()
    errs, valid, skipped = [], [], 0
    for m in mus:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = solve_taylor(g, order=args.order, mu=dict(zip(g.meta["exo_params"], m.tolist())))
        n, T = args.points, len(g.tones)
        radii = [np.sqrt(rng.random(n)) * R for R in dom.radii]
        bias = [rng.uniform(a, b, n) for a, b in zip(dom.bias_lo, dom.bias_hi)]
        w = torus_w(g.tones, g.biases, dom.nw, radii, bias, 2 * np.pi * rng.random((n, T)))
        mm = np.repeat(m[None], n, 0)
        est = ref.error_estimate(w, mm)
        assert est is not None  # a series solved here carries its estimate
        ok = ref.valid(w, mm) & (est <= REFERENCE_EST)
        skipped += int((~ok).sum())
        e = scaled_errors(steady_state(sol, w[ok], mm[ok]), steady_state(ref, w[ok], mm[ok]), names)
        worst = np.max(np.column_stack([e[k] for k in names]), axis=1)
        v = sol.valid(w[ok], mm[ok])
        errs.append(worst)
        valid.append(v)
        rows.append(
            {
                "mu": m.tolist(),
                "compared": int(ok.sum()),
                "worst": float(worst.max(initial=0)),
                "valid": float(v.mean()),
            }
        )
        print(json.dumps(rows[-1]))
    err, val = np.concatenate(errs), np.concatenate(valid)
    tol = sol.tol
    summary = {
        "pinn": args.pinn,
        "model": g.name,
        "reference": f"Taylor series of order {args.order} where its own estimate is below {REFERENCE_EST:g}",
        "tol": tol,
        "points_compared": int(len(err)),
        "points_without_reference": skipped,
        "share_within_tol": float(np.mean(err <= tol)),
        "share_valid": float(np.mean(val)),
        "valid_but_above_tol": int(np.sum(val & (err > tol))),
        "share_certified_of_accurate": float(np.sum(val & (err <= tol)) / max(1, np.sum(err <= tol))),
        "median_error": float(np.median(err)),
        "max_error": float(err.max()),
        "seconds": time.perf_counter() - t0,
        "by_mu": rows,
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "by_mu"}, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
