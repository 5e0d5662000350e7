"""The grid with Omega unknown: its cells, with the ``[estimator]`` section of a grid config
(:class:`regsym.closed_loop.grid.config.Estimator`).

:func:`regsym.closed_loop.grid.run.run_grid` calls :func:`simulate_cells` instead of
:func:`regsym.closed_loop.simulate.simulate`
when the section is enabled. Each feasible cell is run with the online estimate
(:mod:`regsym.closed_loop.simulate_estimated`); with ``compare_known`` (the default) the same cells also run with
Omega known, in the same batch and measured the same way, so the summary compares the two.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ...errors import InputError
from ..estimator import FrequencyEstimator
from ..simulate_estimated import CONVERGED_TOL, omega_range, simulate_estimated

if TYPE_CHECKING:
    from .config import Estimator, Lqr, Sim, Stabilizer

COLUMNS = (
    "omega0",
    "omega_estimate_final",
    "t_converged",
    "converged",
    "time_clamped",
    "mean_abs_error_last",
    "known_mean_abs_error_last",
)


def initial_guesses(est: Estimator, omega_true: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Omega_hat(0) per row: omega0_factor times the true Omega if set, else omega0, else the
    middle of [lo, hi]."""
    if est.omega0_factor is not None:
        return est.omega0_factor * np.asarray(omega_true, dtype=float)
    om0 = (lo + hi) / 2 if est.omega0 is None else est.omega0
    return np.full(len(omega_true), float(om0))


def _median(values) -> float | None:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else None


def simulate_cells(
    gen,
    sol,
    sim: Sim,
    est: Estimator,
    K,
    w0,
    mu,
    feedforward,
    controller,
    *,
    reference=None,
    where: str = "solution",
    headline: int | None = None,
    progress=None,
):
    """The feasible cells (rows of w0 [n, 2], mu [n, 1]) with Omega estimated (the grid's
    ``sim`` and ``est`` sections). Returns
    (result for :func:`regsym.closed_loop.grid.run.run_grid`, one dict of :data:`COLUMNS` per row, a summary);
    ``headline`` is the index of the error the columns report (None: the largest of the errors);
    ``progress`` goes to :func:`regsym.closed_loop.simulate_estimated.simulate_estimated`."""
    if reference is not None:
        raise InputError(
            where,
            "[estimator]",
            f"not with the reference {reference!r}: that reference is one "
            "Solution per cell, valid at the cell's Omega only",
        )
    lo, hi = omega_range(sol, where)
    n = len(w0)
    om0 = initial_guesses(est, mu[:, 0], lo, hi)
    copies = 2 if est.compare_known else 1
    known = np.repeat([False, True][:copies], n)
    res = simulate_estimated(
        gen,
        feedforward,
        K,
        np.tile(w0, (copies, 1)),
        np.tile(mu, (copies, 1)),
        omega_range=(lo, hi),
        estimator=FrequencyEstimator(est.gains()),
        omega0=np.tile(om0, copies),
        noise=est.noise,
        known=known,
        seed=est.seed,
        T=sim.T,
        dt=sim.dt,
        state_bound=sim.state_bound,
        controller=controller,
        progress=progress,
    )

    def last(k):
        v = res.mean_abs_error_last[k]
        v = v.max() if headline is None else v[headline]
        return None if not np.isfinite(v) else float(v)

    rows = []
    for k in range(n):
        tc = res.t_converged[k]
        rows.append(
            {
                "omega0": float(om0[k]),
                "omega_estimate_final": float(res.omega_final[k]),
                "t_converged": None if np.isnan(tc) else float(tc),
                "converged": bool(np.isfinite(tc)),
                "time_clamped": float(res.time_clamped[k]),
                "mean_abs_error_last": last(k),
                "known_mean_abs_error_last": last(n + k) if copies == 2 else None,
            }
        )
    med, known_med = (
        _median(r["mean_abs_error_last"] for r in rows),
        _median(r["known_mean_abs_error_last"] for r in rows),
    )
    summary = {
        "omega_range": [lo, hi],
        "omega0": float(om0[0]) if n and est.omega0_factor is None else None,
        "omega0_used": "factor" if est.omega0_factor is not None else ("middle" if est.omega0 is None else "given"),
        "omega0_factor": est.omega0_factor,
        "noise": est.noise,
        "seed": est.seed,
        "gains": {k: getattr(est, k) for k in ("gain", "filter_bandwidth", "observer_bandwidth")},
        "converged_tol": CONVERGED_TOL,
        "share_converged": (sum(r["converged"] for r in rows) / n) if n else None,
        "median_t_converged": _median(r["t_converged"] for r in rows),
        "median_mean_abs_error_last": med,
        "known_median_mean_abs_error_last": known_med,
        "ratio_to_known": (med / known_med) if med is not None and known_med else None,
        "share_diverged": float(np.mean(res.diverged[:n])) if n else None,
        "known_share_diverged": float(np.mean(res.diverged[n:])) if n and copies == 2 else None,
        "cells_clamped": int(sum(r["time_clamped"] > 0 for r in rows)),
    }
    keep = np.arange(n)
    part = type(res)(
        t_end=res.t_end[keep],
        diverged=res.diverged[keep],
        reason=[res.reason[k] for k in keep],
        mean_abs_error=res.mean_abs_error[keep],
        max_abs_error=res.max_abs_error[keep],
        mean_abs_error_last=res.mean_abs_error_last[keep],
        omega_final=res.omega_final[keep],
        t_converged=res.t_converged[keep],
        time_clamped=res.time_clamped[keep],
    )
    return part, rows, summary


def traces(sol, cells, sim: Sim, lqr: Lqr, stabilizer: Stabilizer, est: Estimator, *, error: int | None = None) -> dict:
    """Omega_hat(t) and the error e(t) (index ``error`` of h; None: the largest |e_k|) of the cells
    (w1(0), Omega), in the grid's loop: its [sim], [lqr], [stabilizer] and [estimator] sections
    (the report's figures)."""
    from ..paper_pd import stabilizer_controller
    from ..simulate import lqr_gain, solution_feedforward

    lo, hi = omega_range(sol, "solution")
    w0 = np.array([[a, 0.0] for a, _ in cells])
    mu = np.array([[om] for _, om in cells])
    L = lqr_gain(sol.gen, q=lqr.q, r=lqr.r)
    ff = solution_feedforward(sol)
    res = simulate_estimated(
        sol.gen,
        ff,
        L.K,
        w0,
        mu,
        omega_range=(lo, hi),
        estimator=FrequencyEstimator(est.gains()),
        omega0=initial_guesses(est, mu[:, 0], lo, hi),
        noise=est.noise,
        seed=est.seed,
        T=sim.T,
        dt=sim.dt,
        state_bound=sim.state_bound,
        record_every=max(1, int(round(0.05 / sim.dt))),
        controller=stabilizer_controller(stabilizer.kind, sol.gen, ff),
    )
    e = res.traces["e"]
    e = np.abs(e).max(axis=2) if error is None else e[:, :, error]
    return {
        "t": res.times,
        "omega_hat": res.traces["omega_hat"],
        "omega": mu[:, 0],
        "e": e,
        "t_converged": res.t_converged,
        "diverged": res.diverged,
        "omega_range": (lo, hi),
    }


def report_lines(s: dict, unit: str = "") -> list[str]:
    """The report's paragraph on a grid run with Omega unknown (its summary's ``estimator``)."""
    fmt = lambda v: "n/a" if v is None else f"{v:.2e}"  # noqa: E731
    guess = (
        f"omega0 = {s['omega0_factor']:g} x Omega"
        if s.get("omega0_factor") is not None
        else f"omega0 = {s['omega0']:g}"
        if s.get("omega0") is not None
        else "omega0: none"
    )
    lines = [
        "## Omega unknown: the online estimator",
        "",
        f"Initial guess {guess}, noise {s['noise']:g} m on the measured w1, gains {s['gains']}; "
        f"Omega_hat clamped to the Solution's range [{s['omega_range'][0]:g}, {s['omega_range'][1]:g}].",
        "",
        "| | share converged (abs(Omega_hat - Omega) < 1e-3 to the end) | median t_converged (s) | "
        f"median mean abs error, last third{unit} | diverged |",
        "|---|---|---|---|---|",
        f"| Omega estimated | {s['share_converged']:.1%} | {fmt(s['median_t_converged'])} | "
        f"{fmt(s['median_mean_abs_error_last'])} | {s['share_diverged']:.1%} |",
    ]
    if s.get("known_median_mean_abs_error_last") is not None:
        lines.append(
            f"| Omega known (same run) | | | {fmt(s['known_median_mean_abs_error_last'])} | "
            f"{s['known_share_diverged']:.1%} |"
        )
    if s.get("ratio_to_known") is not None:
        lines += ["", f"The median with Omega estimated is {s['ratio_to_known']:.2g} times the known-Omega median."]
    if s.get("cells_clamped"):
        lines += [
            "",
            f"In {s['cells_clamped']} cells Omega_hat left the Solution's range for a while; the "
            "controller used the nearest end of the range there.",
        ]
    return lines + [""]
