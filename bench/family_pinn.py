"""A PINN over models/family_toy.py's family against its closed form at random points.

Usage: python bench/family_pinn.py PINN_DIR [--points 2000] [--out FILE.json]

At --points points drawn uniformly (seed 0) in the PINN's disc and its box of (Omega, a), every
state and input of the PINN is compared with the closed form (the model's docstring:
pi_x1 = w1, pi_z = (a w1 - Omega w2) / (a^2 + Omega^2), c = (Omega w2 - sin w1) / a), relative to
max(1, |value|). Printed and saved: the share within 1e-4, the median and largest error, the share
the PINN calls valid, and how many it calls valid where it is not within its tol (must be 0).
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from regsym.solution.loader import load_solution  # noqa: E402
from regsym.solution.protocol import steady_state  # noqa: E402


def closed_form(w, om, a):
    """(x1, z, u1) of family_toy's steady state at points w [N, 2], frequencies om and members a [N]."""
    w1, w2 = w[:, 0], w[:, 1]
    return w1, (a * w1 - om * w2) / (a**2 + om**2), (om * w2 - np.sin(w1)) / a


def main():
    ap = argparse.ArgumentParser(description="A family_toy PINN against the closed form at random points")
    ap.add_argument("pinn")
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    sol = load_solution(args.pinn, allow_unfinished=True)
    if sol.gen.name != "family_toy" or sol.kind != "pinn":
        sys.exit(f"{args.pinn}: a PINN of family_toy is needed (got a {sol.kind} of {sol.gen.name})")
    reg = sol.region()
    assert reg.radius is not None  # one tone: a disc
    rng = np.random.default_rng(0)
    n = args.points
    r, th = reg.radius * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    w = np.column_stack([r * np.cos(th), -r * np.sin(th)])
    mu = reg.mu_lo + rng.random((n, 2)) * (reg.mu_hi - reg.mu_lo)
    ss = steady_state(sol, w, mu)
    ref = dict(zip(("x1", "z", "u1"), closed_form(w, mu[:, 0], mu[:, 1])))
    err = np.max([np.abs(ss[k] - v) / np.maximum(1, np.abs(v)) for k, v in ref.items()], axis=0)
    valid = np.asarray(ss["valid"], dtype=bool)
    out = {
        "pinn": str(args.pinn),
        "points": n,
        "tol": sol.tol,
        "share_within_1e-4": float(np.mean(err < 1e-4)),
        "median": float(np.median(err)),
        "max": float(err.max()),
        "share_valid": float(valid.mean()),
        "valid_but_wrong": int(np.sum(valid & (err > sol.tol))),
        "training_seconds": sol.stats.get("seconds"),
    }
    print(json.dumps(out, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
