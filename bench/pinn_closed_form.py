"""A PINN against its model's closed-form steady state at random points.

Usage: python bench/pinn_closed_form.py PINN_DIR [--points 2000] [--out FILE.json]

For the shipped models with a closed form (each written here from the model's docstring, not
from regsym): ``family_toy`` (pi_x1 = w1, pi_z = (a w1 - Omega w2) / (a^2 + Omega^2),
c = (Omega w2 - sin w1) / a), ``dual_drive`` (the least-norm split of the joint torque
g = M l^2 (-Omega^2 w1 + (g/l) sin w1) + b Omega w2: c_m = g / (W_m D), c_t = r_t g / (W_t D),
D = 1 / W_m + r_t^2 / W_t) and ``pendulum_sampled`` (pi_omega = ((R w)_1 - w1) / h,
c = M l^2 ((pi_omega(R w) - pi_omega(w)) / h + (g/l) sin w1) + b pi_omega(w), R the rotation by
Omega h). At --points points drawn uniformly (seed 0) in the PINN's disc and its box of
parameters, every state and input of the PINN is compared with the closed form, relative to
max(1, |value|). Printed and saved: the share within 1e-4, the median and largest error, the
share the PINN calls valid, and how many it calls valid where it is not within its tol (must be 0).
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from regsym.solution.loader import load_solution  # noqa: E402
from regsym.solution.protocol import steady_state  # noqa: E402

G, L, M, B = 9.81, 0.5, 1.2, 0.3  # the pendulums' parameters (models/dual_drive.py, models/pendulum_sampled.py)


def family_toy(w, mu):
    om, a = mu[:, 0], mu[:, 1]
    w1, w2 = w[:, 0], w[:, 1]
    return {"x1": w1, "z": (a * w1 - om * w2) / (a**2 + om**2), "u1": (om * w2 - np.sin(w1)) / a}


def dual_drive(w, mu, wm=1.0, wt=4.0, rt=0.4):
    om = mu[:, 0]
    g = M * L**2 * (-(om**2) * w[:, 0] + (G / L) * np.sin(w[:, 0])) + B * om * w[:, 1]
    d = 1 / wm + rt**2 / wt
    return {"theta": w[:, 0], "omega": om * w[:, 1], "u_m": g / (wm * d), "u_t": rt * g / (wt * d)}


def pendulum_sampled(w, mu, h=0.05):
    c, s = np.cos(mu[:, 0] * h), np.sin(mu[:, 0] * h)

    def ahead(v):
        return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]])

    def p_omega(v):
        return (ahead(v)[:, 0] - v[:, 0]) / h

    u = M * L**2 * ((p_omega(ahead(w)) - p_omega(w)) / h + (G / L) * np.sin(w[:, 0])) + B * p_omega(w)
    return {"theta": w[:, 0], "omega": p_omega(w), "u_tau": u}


CLOSED_FORMS = {"family_toy": family_toy, "dual_drive": dual_drive, "pendulum_sampled": pendulum_sampled}


def main():
    ap = argparse.ArgumentParser(description="A PINN against its model's closed form at random points")
    ap.add_argument("pinn")
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    sol = load_solution(args.pinn, allow_unfinished=True)
    if sol.gen.name not in CLOSED_FORMS or sol.kind != "pinn":
        sys.exit(
            f"{args.pinn}: a PINN of one of {', '.join(CLOSED_FORMS)} is needed (got a {sol.kind} of {sol.gen.name})"
        )
    reg = sol.region()
    assert reg.radius is not None  # one tone: a disc
    rng = np.random.default_rng(0)
    n = args.points
    r, th = reg.radius * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    w = np.column_stack([r * np.cos(th), -r * np.sin(th)])
    mu = reg.mu_lo + rng.random((n, len(reg.mu_lo))) * (reg.mu_hi - reg.mu_lo)
    ss = steady_state(sol, w, mu)
    ref = CLOSED_FORMS[sol.gen.name](w, mu)
    err = np.max([np.abs(ss[k] - v) / np.maximum(1, np.abs(v)) for k, v in ref.items()], axis=0)
    valid = np.asarray(ss["valid"], dtype=bool)
    out = {
        "model": sol.gen.name,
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
