"""The paper's grid experiment: w1(0) x Omega cells, each a 30 s closed-loop run; for a model of
several tones or biases, cells over any of its exosystem states and parameters (the [axes] table).

Numerics only: returns the cells and a summary; the CLI writes them. The default axes come
from the model (its ``exo_radius`` and ``exo_params`` range, :func:`default_axes`), within the
Solution's region; each cell records every error of the model by name (``error_names``) and
the summary one of them (:func:`headline_error`). With ``invalid="refuse"`` a cell to simulate
where the Solution is not valid is an InputError (:func:`.cells.validity_problem` says why); with
``invalid="skip"`` (the CLI's default) such cells are not simulated, and say why.

A cell (w1(0), Omega) follows the exosystem orbit that starts at (w1(0), 0): the circle
|w| = w1(0) at mu = Omega; a cell of several tones the torus through its w(0). Where the
Solution carries an error estimate (a PINN's orbit check or error map, a Taylor series' truncation estimate),
each cell records the largest estimate on that circle (or torus)
(``error_estimate``; empty where unknown) and whether the Solution is valid on all of it
(``valid``); the summary counts the cells outside the validated region.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from ...errors import InputError, NumericalError, OptionError
from ...solution.baseline.orbit import solve_orbit
from ...solution.baseline.torus import solve_torus
from ...solution.feedforward import feedforward_on
from ...solution.protocol import Solution
from ...solution.solvability import reference_anchor
from ...symbolic.generated import Generated, error_names
from ..orbit_feedforward import StageFeedforward, orbit_feedforward, stacked_orbit_feedforward
from ..paper_pd import stabilizer_controller
from ..simulate import lqr_gain, simulate, solution_feedforward
from .cells import (
    INVALID,
    cell_error_estimate,
    check_cells_valid,
    grid_cells,
    orbit_feasible,
    validated_region_summary,
)
from .config import Axis, ExoAxes, GridConfig, Lqr, OmegaAxis, Sim, Stabilizer, W1Axis

if TYPE_CHECKING:
    import torch

W1_CELLS, OMEGA_CELLS = 24, 11  # default axis lengths (the helicopter's 264 cells)
AMPLITUDE_CELLS = 12  # several tones with one parameter: the first tone's amplitude axis
FAMILY_CELLS = 3  # each family parameter's default axis: its range's ends and middle


def _axis(lo: float, hi: float, n: int):
    """An [axes] entry: n values from lo to hi, or the one value lo where hi == lo."""
    return float(lo) if hi <= lo else (float(lo), float(hi), (float(hi) - float(lo)) / (n - 1))


def axes_table_region(gen: Generated, sol: Solution | None):
    """(radii [T], bias ranges [(lo, hi)] [B], mu_lo [p], mu_hi [p], on_torus) where a grid of a
    several-tone model may run: the model's ``exo_radius`` per tone, its biases' and parameters'
    ranges, within the Solution's region (a series' or a PINN's domain and mu; a torus Solution's
    one torus, on_torus True)."""
    meta = gen.meta
    T = len(gen.tones)
    declared = meta.get("exo_radius")
    radii = np.full(T, np.inf) if declared is None else np.atleast_1d(np.asarray(declared, dtype=float))
    if len(radii) == 1 and T > 1:
        radii = np.full(T, radii[0])
    bias = [tuple(r) for r in gen.bias_ranges]
    params = meta["exo_params"]
    lo = np.array([float(meta["exo_param_ranges"][p][0]) for p in params])
    hi = np.array([float(meta["exo_param_ranges"][p][1]) for p in params])
    on_torus = False
    if sol is not None:
        reg = sol.region()
        if reg.single_mu:
            lo = hi = np.asarray(reg.mu_lo, dtype=float)
        else:
            lo, hi = np.maximum(lo, reg.mu_lo), np.minimum(hi, reg.mu_hi)
        dom = getattr(sol, "domain", None)
        if dom is not None:  # a series' or a PINN's product of discs and bias ranges
            radii = np.minimum(radii, dom.radii)
            bias = [(max(a, float(c)), min(b, float(d))) for (a, b), c, d in zip(bias, dom.bias_lo, dom.bias_hi)]
        elif sol.kind == "torus":  # its one torus
            radii = np.asarray(sol.radii, dtype=float)  # pyright: ignore[reportAttributeAccessIssue]
            bias = [(float(v), float(v)) for v in np.atleast_1d(sol.arrays["bias"])]
            on_torus = True
        elif reg.radius is not None:  # one tone (a model with a family): its disc, or its orbit
            radii = np.minimum(radii, reg.radius)
            on_torus = reg.on_orbit
    if np.any(hi < lo) or any(b < a for a, b in bias):
        raise InputError(
            gen.folder,
            "exo_params",
            f"the {sol.kind if sol else ''} Solution's parameter or bias ranges lie outside those {gen.name} "
            "declares: no default grid axes; give the grid config's [axes]",
        )
    if not np.all(np.isfinite(radii)):
        raise InputError(gen.folder, "exo_radius", "the model declares none: give the grid config's [axes]")
    return radii, bias, lo, hi, on_torus


def axes_table_defaults(gen: Generated, sol: Solution | None = None) -> ExoAxes:
    """The default [axes] of a model with several tones or biases: each tone starts at half its
    radius (its first state at R_k / 2, the second at 0: the middle of its disc, where a trained
    operator is validated on both sides), each bias at the middle of its range; the first two
    exosystem parameters that vary are the axes (OMEGA_CELLS values each over their range; where
    fewer than two vary, the first tones' amplitudes R/12 .. R fill the axes), any further one at
    the middle of its range; each family parameter an axis of FAMILY_CELLS values over its range;
    all within the Solution's region (:func:`axes_table_region`; a torus or orbit Solution's
    cells lie on its own torus). A one-tone model with a family has these axes too."""
    meta = gen.meta
    radii, bias, lo, hi, on_torus = axes_table_region(gen, sol)
    states, params = meta["exo_states"], meta["exo_params"]
    items: dict = {}
    for (i, j), R in zip(gen.tones, radii):  # a torus Solution's own torus; else the middle of each disc
        items[states[i]], items[states[j]] = float(R) if on_torus else float(R) / 2, 0.0
    for b, (a, z) in zip(gen.biases, bias):
        items[states[b]] = (a + z) / 2
    free = [k for k, p in enumerate(params) if hi[k] > lo[k] and p not in gen.family][:2]
    for k, p in enumerate(params):
        if p in gen.family:  # a family parameter: its range's ends and middle
            items[p] = _axis(lo[k], hi[k], FAMILY_CELLS)
        else:
            items[p] = _axis(lo[k], hi[k], OMEGA_CELLS) if k in free else float((lo[k] + hi[k]) / 2)
    if not on_torus:  # fewer than two parameters vary: the first tones' amplitudes fill the axes
        for (i, _), R in list(zip(gen.tones, radii))[: 2 - len(free)]:
            items[states[i]] = _axis(float(R) / AMPLITUDE_CELLS, float(R), AMPLITUDE_CELLS)
    return ExoAxes.from_mapping(
        {n: dict(zip(("start", "stop", "step"), v)) if isinstance(v, tuple) else v for n, v in items.items()},
        f"the default grid axes of {gen.name}",
    )


def default_axes(gen: Generated, sol: Solution | None = None) -> dict[str, Axis] | ExoAxes:
    """The grid's default axes for a model, {"w1": W1Axis, "Omega": OmegaAxis}: w1(0) = R/24 .. R
    (24 values) with R the model's ``exo_radius``, and Omega over the range its ``exo_params``
    declare (11 values); both within the region of ``sol`` where one is given (its radius, its
    single mu or its mu range; an orbit Solution gives its one circle). For the helicopter these
    are the paper's 264 cells (GridConfig's default axes). A model with several tones or biases:
    :func:`axes_table_defaults`."""
    if not gen.one_tone or gen.family:
        return axes_table_defaults(gen, sol)
    return one_tone_axes(gen, sol)


def one_tone_axes(gen: Generated, sol: Solution | None = None) -> dict[str, Axis]:
    """:func:`default_axes` of a one-tone model: {"w1": W1Axis, "Omega": OmegaAxis}."""
    meta = gen.meta
    if list(meta["exo_params"]) != ["Omega"]:
        raise InputError(
            gen.folder,
            "exo_params",
            "the grid needs exactly one exosystem parameter, named Omega "
            f"(this model has {', '.join(meta['exo_params']) or 'none'})",
        )
    lo, hi = (float(v) for v in meta["exo_param_ranges"]["Omega"])
    R = meta.get("exo_radius")
    orbit_r = None
    if sol is not None:
        reg = sol.region()
        if reg.radius is not None:
            if reg.on_orbit:
                orbit_r = reg.radius
            R = reg.radius if R is None else min(float(R), reg.radius)
        if reg.single_mu:
            lo = hi = float(reg.mu_lo[0])
        else:
            lo, hi = max(lo, float(reg.mu_lo[0])), min(hi, float(reg.mu_hi[0]))
        if hi < lo:
            raise InputError(
                gen.folder,
                "exo_params",
                f"the {sol.kind} Solution's Omega range [{float(reg.mu_lo[0]):g}, {float(reg.mu_hi[0]):g}] "
                f"lies outside the range {gen.name} declares: no default Omega axis; give the grid config's [Omega]",
            )
    where = f"the default grid axes of {gen.name}" + (f" within the {sol.kind} Solution's region" if sol else "")
    if orbit_r is not None:
        w1 = W1Axis.from_mapping({"start": orbit_r, "stop": orbit_r, "step": orbit_r}, where)
    elif R is None:
        raise InputError(gen.folder, "exo_radius", "the model declares none: give the grid config's [w1] axis")
    else:
        R = float(R)
        w1 = W1Axis.from_mapping({"start": R / W1_CELLS, "stop": R, "step": R / W1_CELLS}, where)
    step = (hi - lo) / (OMEGA_CELLS - 1) if hi > lo else 1.0
    om = OmegaAxis.from_mapping({"start": lo, "stop": hi, "step": step}, where)
    return {"w1": w1, "Omega": om}


def headline_error(meta: dict) -> str:
    """The error a grid summarises: the one the model's reference figures are about, else the
    model's only error, else ``worst`` (per run, the largest of the errors' mean |e|)."""
    fig = meta.get("reference_figures")
    if fig:
        return fig["error"]
    names = error_names(meta)
    return names[0] if len(names) == 1 else "worst"


def _reference_solution(gen: Generated, w0, mu) -> Solution:
    """The exact reference of the run from w0 at mu: orbit collocation on its circle (one tone),
    torus collocation on its torus (several tones and biases)."""
    params = dict(zip(gen.meta["exo_params"], (float(v) for v in mu)))
    anchor = reference_anchor(gen)  # more inputs than outputs: the least-norm member
    if gen.one_tone:
        return solve_orbit(gen, radius=float(np.hypot(*w0)), mu=params, anchor=anchor)
    from ...solution.torus_map import invariants

    inv = [float(v[0]) for v in invariants(gen, np.asarray(w0, dtype=float)[None])]
    T, names = len(gen.tones), gen.meta["exo_states"]
    bias = {names[b]: v for b, v in zip(gen.biases, inv[T:])}
    return solve_torus(gen, radii=inv[:T], mu=params, bias=bias, anchor=anchor)


def simulate_in_grid_loop(gen: Generated, ff, w0, mu, sim: Sim, lqr: Lqr, stabilizer: Stabilizer, **options):
    """:func:`regsym.closed_loop.simulate.simulate` of runs from w0 at mu with the feedforward ``ff`` in a grid's
    loop: its LQR weights and stabilizer, horizon, RK4 step and state bound (the sections of its
    GridConfig); ``options`` go to simulate (e.g. record_every). What the report's traces and
    the bounded cells run, so that they are the loop the grid's cells ran."""
    L = lqr_gain(gen, q=lqr.q, r=lqr.r)
    return simulate(
        gen,
        ff,
        L.K,
        w0,
        mu,
        T=sim.T,
        dt=sim.dt,
        state_bound=sim.state_bound,
        controller=stabilizer_controller(stabilizer.kind, gen, ff),
        **options,
    )


def _lqr_figures(L, dt: float, discrete: bool) -> dict:
    """What the summary records of the closed loop's eigenvalues: in continuous time the slowest
    real part and the fastest |eigenvalue| times the RK4 step; in discrete time the largest modulus."""
    ev = L.closed_loop_eigenvalues
    if discrete:
        return {"closed_loop_eigenvalue_largest_modulus": float(np.abs(ev).max())}
    return {
        "slowest_closed_loop_eigenvalue_real": float(np.real(ev).max()),
        "max_abs_eigenvalue_times_dt": float(np.abs(ev).max() * dt),
    }


def run_grid(
    gen: Generated,
    sol: Solution | None,
    cfg: GridConfig,
    *,
    reference: str | None = None,
    training_points=None,
    progress=None,
    invalid: str = "ignore",
    where: str = "solution",
    feedforward: str = "fourier",
    device: str | torch.device = "cpu",
) -> dict:
    """Simulate every feasible cell; reference='orbit' uses an orbit collocation per cell instead of sol.

    ``cfg``: the grid config; each of its sections goes to the function that reads it (the axes
    give the cells, ``sim`` the runs, ``lqr`` the gain, ``stabilizer`` the controller,
    ``estimator`` :func:`regsym.closed_loop.grid.estimated.simulate_cells` where it is enabled).

    ``feedforward``: "fourier" computes the Solution's (pi, c) once per cell along its orbit (w(t)
    is exogenous; :func:`solution_orbit_feedforward`), "per-stage" evaluates the Solution at every
    RK4 stage and the plant in torch (the earlier path: the same errors to about 1e-13, many times
    slower; kept as the check of the first, which evaluates the plant through its generated C).

    ``invalid`` says what to do with cells to simulate where ``sol`` is not valid (outside its
    region, or its error estimate above tol or unknown): "ignore", "refuse" (InputError naming
    ``where`` (the Solution's folder), the first such cell and why, before any simulation), "warn"
    (a RangeWarning, then simulated) or "skip" (a RangeWarning; not simulated, each with its
    reason, and counted in the summary's ``not_simulated_invalid``). They are recorded ``valid:
    false`` in every case.

    ``device``: where the closed loop's tensors live (regsym.device); the estimator's grid runs on
    the CPU only. ``progress(event)``, when given, is told of each cell's feasibility, the
    feedforward's start and end and the simulation's steps ({"phase", unit: done, "of"})."""
    import torch

    device = torch.device(device)
    steps_d = cfg.sim.check_time(gen.discrete, gen.name)  # a discrete-time model's samples per run; None: RK4
    if steps_d is not None:
        if cfg.estimator.enabled:
            gen.require_continuous("the grid's [estimator] (Omega estimated online)")
        if cfg.stabilizer.kind != "lqr":
            raise OptionError(
                "stabilizer", cfg.stabilizer.kind, f"{gen.name} is in discrete time: its grid runs the LQR"
            )
        if device.type != "cpu":
            raise OptionError("device", str(device), f"{gen.name} is in discrete time: its grid runs on the CPU")
    if cfg.estimator.enabled and device.type != "cpu":
        raise OptionError("device", str(device), "the grid's [estimator] section runs on the CPU only")
    if cfg.estimator.enabled:
        gen.require_one_tone("the grid's [estimator] (Omega estimated online)")
    t0 = time.perf_counter()
    cells = grid_cells(gen, cfg)
    if cells.plant_mu is not None and (steps_d is not None or cfg.estimator.enabled):
        what = "a discrete-time grid" if steps_d is not None else "the grid's [estimator]"
        raise OptionError("mismatch", ", ".join(n for n, _ in cfg.mismatch.items), f"not with {what}")
    one_tone = gen.one_tone
    feasible = np.zeros(len(cells), dtype=bool)
    groups = []
    estimates: list[dict | None] = [None] * len(cells)
    for i in range(len(cells)):
        w0, mu_i = cells.w0[i], cells.mu[i]
        if reference is None:  # the Solution's own estimate; an orbit reference has none
            assert sol is not None  # only an orbit reference runs without a Solution
            estimates[i] = cell_error_estimate(sol, w0, mu_i)
        if reference == "orbit":
            try:
                orb = _reference_solution(gen, w0, mu_i)
                feasible[i] = bool(orb.metrics["feasible"])
                if feasible[i]:
                    groups.append((np.array([i]), orb))
            except NumericalError:
                feasible[i] = False
        else:
            assert sol is not None
            feasible[i] = orbit_feasible(sol, w0, mu_i)
        if progress is not None:
            progress({"phase": "feasibility", "cell": i + 1, "of": len(cells)})
    t_feas = time.perf_counter() - t0
    if invalid not in INVALID:
        raise OptionError("invalid", invalid, f"choose from {', '.join(INVALID)}")
    skipped: dict[int, str] = {}
    if reference is None and invalid != "ignore":
        skipped = check_cells_valid(sol, cells, feasible, estimates, invalid, where)
    simulated = feasible.copy()
    simulated[list(skipped)] = False
    idx = np.nonzero(simulated)[0]
    L = lqr_gain(gen, q=cfg.lqr.q, r=cfg.lqr.r)
    w0, mu = cells.w0[idx], cells.mu[idx]
    t_ff = time.perf_counter()
    if progress is not None:
        progress({"phase": "feedforward", "cell": 0, "of": len(idx)})
    names = error_names(gen.meta)
    head = headline_error(gen.meta)
    est_on = cfg.estimator.enabled
    if steps_d is not None:  # discrete time: each run steps the plant's own map, per sample
        from ..discrete import simulate_discrete

        ff_info = {
            "kind": "samples",
            "note": "the Solution is evaluated inside the simulation, a block of samples at a time",
        }
        if progress is not None:
            progress({"phase": "feedforward", "cell": len(idx), "of": len(idx)})
        t1 = time.perf_counter()
        tracked = [orb for _, orb in groups] if reference == "orbit" else sol  # each cell's own orbit, or the Solution
        assert tracked is not None  # only an orbit reference runs without a Solution
        res = (
            simulate_discrete(
                tracked,
                L.K,
                w0,
                mu,
                steps=steps_d,
                state_bound=cfg.sim.state_bound,
                record=False,
                progress=progress,
            )
            if len(idx)
            else None
        )
    else:
        ff_info: dict = {"kind": "orbit"}
        if est_on and reference is None:
            feedforward = "per-stage"  # the estimate leaves the cells' orbits: the Solution at every stage
        if reference == "orbit":  # row k <-> feasible cell k
            refs = [orb for _, orb in groups]
            ff = stacked_orbit_feedforward(gen, refs) if one_tone else StageFeedforward(refs)
            ff_info = {"kind": "orbit" if one_tone else "torus"}
        elif not one_tone:  # several tones: no one phase to expand in; the Solution at every stage
            assert sol is not None
            ff, ff_info = StageFeedforward(sol), {"kind": "stages"}
        elif feedforward == "fourier":
            assert sol is not None
            # row k <-> feasible cell k
            ff, ff_info = orbit_feedforward(sol, w0.reshape(-1, 2), mu, cfg.sim.T, cfg.sim.dt)
        elif feedforward == "per-stage":
            assert sol is not None
            ff, ff_info = solution_feedforward(sol), {"kind": "per-stage"}
        else:
            raise InputError("feedforward", feedforward, "choose fourier or per-stage")
        ff = feedforward_on(ff, device)
        ctl = stabilizer_controller(cfg.stabilizer.kind, gen, ff)
        if progress is not None:
            progress({"phase": "feedforward", "cell": len(idx), "of": len(idx)})
        t1 = time.perf_counter()
        if est_on:  # Omega unknown: the estimator's closed loop (regsym.closed_loop.grid.estimated)
            from .estimated import COLUMNS, simulate_cells

            res, est_rows, est_summary = (
                simulate_cells(
                    gen,
                    sol,
                    cfg.sim,
                    cfg.estimator,
                    L.K,
                    w0,
                    mu,
                    ff,
                    ctl,
                    reference=reference,
                    where=where,
                    headline=names.index(head) if head in names else None,
                    progress=progress,
                )
                if len(idx)
                else (None, [], {})
            )
        else:
            res = (
                simulate(
                    gen,
                    ff,
                    L.K,
                    w0,
                    mu,
                    T=cfg.sim.T,
                    dt=cfg.sim.dt,
                    state_bound=cfg.sim.state_bound,
                    controller=ctl,
                    plant="torch" if feedforward == "per-stage" else "c",
                    plant_mu=None if cells.plant_mu is None else cells.plant_mu[idx],
                    device=device,
                    progress=progress,
                )
                if len(idx)
                else None
            )
    t_sim = time.perf_counter() - t1
    col = f"mean_abs_{head}"
    out_cells = []
    k_of = {int(i): k for k, i in enumerate(idx)}
    train = {(round(a, 6), round(b, 6)) for a, b in (training_points or [])}
    others = [n for n in names if n != head]
    for i in range(len(cells)):
        at = dict(zip(cells.names, (float(v) for v in cells.values[i])))
        row = {
            **at,
            "feasible": bool(feasible[i]),
            "diverged": False,
            col: None,
            f"max_abs_{head}": None,
            "t_end": None,
            "reason": "",
            "training": one_tone and (round(at.get("w1", 0.0), 6), round(at.get("Omega", 0.0), 6)) in train,
        }
        if est_on:
            row.update(dict.fromkeys(COLUMNS))
        for n in others:
            row[f"mean_abs_{n}"] = row[f"max_abs_{n}"] = None
        if simulated[i]:
            assert res is not None  # a simulated cell has a result
            k = k_of[i]
            row["diverged"] = bool(res.diverged[k])
            row["t_end"] = float(res.t_end[k])
            row["reason"] = res.reason[k]
            if est_on:
                row.update(est_rows[k])
            if not res.diverged[k]:
                for j, n in enumerate(names):
                    row[f"mean_abs_{n}"] = float(res.mean_abs_error[k, j])
                    row[f"max_abs_{n}"] = float(res.max_abs_error[k, j])
                if head == "worst":
                    row[col] = float(res.mean_abs_error[k].max())
                    row["max_abs_worst"] = float(res.max_abs_error[k].max())
        elif i in skipped:
            row["reason"] = f"not simulated: the Solution is not valid here ({skipped[i]})"
        else:
            row["reason"] = "no feasible steady state on this orbit"
        est = estimates[i]
        row["error_estimate"] = est["error_estimate"] if est is not None else None
        row["valid"] = est["valid"] if est is not None else None
        out_cells.append(row)
    ok = [c[col] for c in out_cells if c[col] is not None]
    n_feas = int(feasible.sum())
    n_sim = int(simulated.sum())
    summary = {
        "cells": len(cells),
        "feasible": n_feas,
        "simulated_ok": len(ok),
        "median": float(np.median(ok)) if ok else None,
        "mean": float(np.mean(ok)) if ok else None,
        "max": float(np.max(ok)) if ok else None,
        "share_diverged": (sum(c["diverged"] for c in out_cells) / n_sim) if n_sim else None,
        "share_infeasible": 1 - n_feas / len(cells),
        "not_simulated_invalid": len(skipped),
        "stabilizer": cfg.stabilizer.kind,
        "lqr": {**cfg.lqr.as_dict(), **_lqr_figures(L, cfg.sim.dt, steps_d is not None)},
        "seconds": {
            "feasibility": t_feas,
            "feedforward": t1 - t_ff,
            "simulation": t_sim,
            "total": time.perf_counter() - t0,
        },
        "feedforward": ff_info,
        "reference": reference or "solution",
        "error": head,
        "column": col,
        "error_names": names,
    }
    output = getattr(sol, "output", None)  # a PINN's steady state: its network's, or their refinement
    if output is not None:
        summary["solution_output"] = output
    if steps_d is not None:
        summary.update(time="discrete", steps=steps_d)
    if cfg.axes_table:  # an [axes] grid: which columns a cell records, and which of them vary
        summary.update(axes=cells.varying, columns=cells.names)
    if cells.plant_mu is not None:  # the plant at another member: each cell's error is the mismatch's too
        summary["mismatch"] = [f"mismatch_{n}" for n, _ in cfg.mismatch.items]
    if est_on:
        summary["estimator"] = est_summary
    if any(e is not None and e["estimated"] for e in estimates):
        assert sol is not None  # estimates are the Solution's
        summary["validated_region"] = validated_region_summary(out_cells, sol.tol)
    return {"cells": out_cells, "summary": summary}
