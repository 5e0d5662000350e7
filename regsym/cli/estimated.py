"""`regsym simulate --estimate-omega`: one closed-loop run with Omega estimated online.

Parse and write only; the numerics are :mod:`regsym.closed_loop.simulate_estimated` and
:mod:`regsym.closed_loop.estimator`.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import warnings
from pathlib import Path

from ..errors import InputError, NumericalError, RangeWarning


def add_flags(sm) -> None:
    """Add the flags of Omega estimated online (--estimate-omega and its options) to the
    simulate parser ``sm``."""
    sm.add_argument(
        "--estimate-omega",
        action="store_true",
        help="Omega unknown: the controller uses an online estimate of (w1, w2, Omega) from the "
        "measured w1 alone (several tones: of every tone's state and frequency from the sum of the tones' "
        "first states and the bias; docs/estimator.md); needs a Solution over a range of Omega (a PINN)",
    )
    sm.add_argument(
        "--omega0",
        type=weights,
        default=None,
        help="with --estimate-omega: the initial guess of Omega (default: the middle of the Solution's range); "
        "several tones: one per tone, comma-separated, in the order of the tones in exo_states",
    )
    sm.add_argument(
        "--noise",
        type=float,
        default=0.0,
        help="with --estimate-omega: standard deviation of the noise on the measured w1 (m; default 0)",
    )
    sm.add_argument("--seed", type=int, default=0, help="with --noise: the noise's random seed")


def weights(text: str):
    """An LQR weight flag: one number, or one per state or input, comma-separated."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or a comma-separated list of numbers") from None
    return vals[0] if len(vals) == 1 else vals


def check_weights(q, names: list, flag: str) -> None:
    """InputError unless ``q`` is one number or one per name."""
    if isinstance(q, list) and len(q) != len(names):
        raise InputError(
            flag,
            ",".join(f"{v:g}" for v in q),
            f"give one weight or {len(names)}, one per state ({', '.join(names)}); got {len(q)}",
        )


def wanted(args) -> bool:
    """Whether the run estimates Omega; InputError for an estimator flag without --estimate-omega."""
    if not args.estimate_omega:
        given = [
            f
            for f, v in (
                ("--omega0", args.omega0 is not None),
                ("--noise", bool(args.noise)),
                ("--seed", bool(args.seed)),
            )
            if v
        ]
        if given:
            raise InputError(", ".join(given), "flag", "only with --estimate-omega")
    return bool(args.estimate_omega)


def run(args, sol, L, w0: list, mu: list, write, progress=None) -> int:
    """The run, its summary.json and trace.csv (``write(files)``), the summary printed;
    ``progress`` is told of the run's steps (regsym.cli.progress)."""
    import numpy as np

    from ..closed_loop.grid.run import headline_error
    from ..closed_loop.paper_pd import stabilizer_controller
    from ..closed_loop.simulate import solution_feedforward
    from ..closed_loop.simulate_estimated import CONVERGED_TOL, estimator_for, simulate_estimated
    from ..symbolic.generated import error_names

    meta = sol.gen.meta
    est, (lo, hi), idx = estimator_for(sol, args.dir)
    lo_a, hi_a = np.atleast_1d(lo), np.atleast_1d(hi)
    guess = (lo_a + hi_a) / 2 if args.omega0 is None else np.atleast_1d(np.asarray(args.omega0, dtype=float))
    if len(guess) != len(lo_a):
        raise InputError("--omega0", str(args.omega0), f"give one initial guess per tone ({len(lo_a)})")
    if not (np.all(np.isfinite(guess)) and np.all(guess > 0)):
        raise InputError("--omega0", str(args.omega0), "must be a finite positive number (rad/s)")
    one = sol.gen.one_tone
    omega0 = float(guess[0]) if one else guess.tolist()
    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise InputError("--noise", str(args.noise), "must be a finite number >= 0 (metres)")
    if args.seed < 0:
        raise InputError("--seed", str(args.seed), "must be >= 0")
    ff = solution_feedforward(sol)
    ctl = stabilizer_controller(args.stabilizer, sol.gen, ff)
    every = max(1, int(round(0.05 / args.dt)))
    res = simulate_estimated(
        sol.gen,
        ff,
        L.K,
        [w0],
        [mu],
        omega_range=(lo, hi),
        estimator=est,
        omega0=guess,
        noise=args.noise,
        seed=args.seed,
        T=args.T,
        dt=args.dt,
        controller=ctl,
        record_every=every,
        progress=progress,
    )
    names = error_names(meta)
    head = headline_error(meta)
    om_names = [meta["exo_params"][p] for p in idx]
    final = np.atleast_1d(res.omega_final[0])
    truth = np.array([mu[p] for p in idx])
    div = bool(res.diverged[0])
    last = res.mean_abs_error_last[0]
    head_last = None if div else float(last.max() if head not in names else last[names.index(head)])
    tc = res.t_converged[0]
    summary = {
        "model": sol.gen.name,
        "solution": sol.kind,
        "w0": w0,
        "mu": mu,
        "T": args.T,
        "dt": args.dt,
        "estimate_omega": True,
        "omega0": omega0,
        "noise": args.noise,
        "seed": args.seed,
        "omega_range": [lo, hi] if one else {n: [float(a), float(b)] for n, a, b in zip(om_names, lo_a, hi_a)},
        "omega_estimate_final": float(res.omega_final[0]) if one else dict(zip(om_names, final.tolist())),
        "omega_error_final": float(abs(res.omega_final[0] - mu[0]))
        if one
        else dict(zip(om_names, np.abs(final - truth).tolist())),
        "t_converged": None if np.isnan(tc) else float(tc),
        "converged_tol": CONVERGED_TOL,
        "time_clamped": float(res.time_clamped[0]),
        "error": head,
        "mean_abs_error_last": head_last,
        "mean_abs_error_last_by_name": {n: (None if div else float(v)) for n, v in zip(names, last)},
        "diverged": div,
        "t_end": float(res.t_end[0]),
        "reason": res.reason[0],
        "mean_abs_error": {n: (None if div else float(v)) for n, v in zip(names, res.mean_abs_error[0])},
        "max_abs_error": {n: float(v) for n, v in zip(names, res.max_abs_error[0])},
        "stabilizer": args.stabilizer,
        "lqr": {"q": args.lqr_q, "r": args.lqr_r},
        "estimator_gains": {k: getattr(est.g, k) for k in ("gain", "filter_bandwidth", "observer_bandwidth")},
    }
    if res.time_clamped[0] > 0:
        where_range = f"range [{lo:g}, {hi:g}]" if one else "ranges"
        summary["clamped"] = (
            f"Omega_hat was outside the Solution's {where_range} for "
            f"{res.time_clamped[0]:.2f} s; the controller used the nearest end of the range there"
        )
        warnings.warn(f"{args.dir}: {summary['clamped']}", RangeWarning, stacklevel=2)
    buf = io.StringIO()
    w_names = meta["exo_states"]
    buf.write(
        "t,w1,"
        + ",".join(names)
        + ","
        + ",".join(meta["inputs"])
        + (",Omega_hat," if one else "," + ",".join(f"{n}_hat" for n in om_names) + ",")
        + ",".join(f"{n}_hat" for n in w_names)
        + "\n"
    )
    tr = res.traces
    assert res.times is not None  # recorded: record_every > 0
    for j, t in enumerate(res.times):
        om_row = np.atleast_1d(tr["omega_hat"][0, j])
        row = [t, tr["w1"][0, j], *tr["e"][0, j], *tr["u"][0, j], *om_row, *tr["w_hat"][0, j]]
        buf.write(",".join(f"{v:.17g}" for v in row) + "\n")
    write(Path(args.out), {"summary.json": json.dumps(summary, indent=2) + "\n", "trace.csv": buf.getvalue()})
    print(
        json.dumps(summary)
        if args.json
        else f"wrote {args.out}: Omega_hat(T) = {', '.join(f'{v:.6g}' for v in final)}, mean |{head}| over the "
        f"last third = {head_last}"
    )
    if div:
        raise NumericalError(f"the closed loop diverged at t = {res.t_end[0]:.2f} s: {res.reason[0]}")
    return 0
