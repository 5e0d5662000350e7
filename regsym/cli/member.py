"""`regsym simulate --estimate-member`: one closed-loop run with the plant's family member estimated online.

Parse and write only; the numerics are :mod:`regsym.closed_loop.member_estimator`.
"""

from __future__ import annotations

from ..errors import InputError, NumericalError


def add_flags(sm) -> None:
    """Add --estimate-member to the simulate parser ``sm``."""
    sm.add_argument(
        "--estimate-member",
        action="store_true",
        help="a model with a family: the plant's member (--plant-set) unknown to the regulator, which starts "
        "from the member --set gives (default the nominal) and follows an online estimate from the measured "
        "state (docs/closed-loop.md, 'Adaptive regulation'); needs a Solution over the family's range (a PINN)",
    )


def wanted(args) -> bool:
    """Whether the run estimates the member."""
    return bool(getattr(args, "estimate_member", False))


def member_bounds(sol, where):
    """(lo, hi) of each family parameter that the Solution is valid over (its region within the
    family's range); InputError naming ``where`` for a model without a family or a Solution at one
    member (a baseline)."""
    import numpy as np

    from ..closed_loop.member_estimator import family_columns

    idx, lo, hi = family_columns(sol.gen)
    reg = sol.region()
    lo = np.maximum(lo, np.asarray(reg.mu_lo, dtype=float)[idx])
    hi = np.minimum(hi, np.asarray(reg.mu_hi, dtype=float)[idx])
    names = list(sol.gen.family)
    for k, n in enumerate(names):
        if not hi[k] > lo[k]:
            raise InputError(
                where,
                f"{sol.kind} Solution",
                f"valid at {n} = {lo[k]:g} only: with the member estimated online the controller needs a "
                "Solution over the family's range (a PINN trained over it)",
            )
    return lo, hi


def run(args, sol, L, w0: list, mu: list, plant_mu: list, write, progress=None) -> int:
    """The run, its summary.json and trace.csv (``write``: the simulate writer), the summary printed."""
    import numpy as np

    from ..closed_loop.member_estimator import CONVERGED_TOL, family_columns, simulate_member_estimated
    from ..closed_loop.simulate import solution_feedforward
    from ..symbolic.generated import error_names

    meta = sol.gen.meta
    lo, hi = member_bounds(sol, args.dir)
    idx, _, _ = family_columns(sol.gen)
    res = simulate_member_estimated(
        sol.gen,
        solution_feedforward(sol),
        L.K,
        [w0],
        [mu],
        plant_mu=[plant_mu],
        bounds=(lo, hi),
        T=args.T,
        dt=args.dt,
        record_every=max(1, int(round(0.05 / args.dt))),
        progress=progress,
    )
    names = error_names(meta)
    fam = list(sol.gen.family)
    bad = bool(res.diverged[0])
    summary = {
        "model": sol.gen.name,
        "solution": sol.kind,
        "w0": w0,
        "mu": mu,
        "plant_mu": plant_mu,
        "T": args.T,
        "dt": args.dt,
        "diverged": bad,
        "t_end": float(res.t_end[0]),
        "reason": res.reason[0],
        "estimated_member": {
            "names": fam,
            "initial": [mu[i] for i in idx],
            "true": [plant_mu[i] for i in idx],
            "final": None if bad else res.member_final[0].tolist(),
            "tol": CONVERGED_TOL,
            "t_converged": None if np.isnan(res.t_converged[0]) else float(res.t_converged[0]),
            "range": [lo.tolist(), hi.tolist()],
        },
        "mean_abs_error": {n: (None if bad else float(v)) for n, v in zip(names, res.mean_abs_error[0])},
        "mean_abs_error_last": {n: (None if bad else float(v)) for n, v in zip(names, res.mean_abs_error_last[0])},
        "max_abs_error": {n: float(v) for n, v in zip(names, res.max_abs_error[0])},
        "stabilizer": "lqr",
        "lqr": {"q": args.lqr_q, "r": args.lqr_r},
    }
    extra = {f"{n}_hat": res.traces["member_hat"][0, :, k] for k, n in enumerate(fam)}
    write(args, summary, res, "t", names, meta["inputs"], extra)
    if bad:
        raise NumericalError(f"the closed loop diverged at t = {res.t_end[0]:.2f} s: {res.reason[0]}")
    return 0
