"""Closed-loop subcommands (simulate, grid, report); registered by regsym.cli.main. Parse, call, print."""

from __future__ import annotations

import json
from pathlib import Path

from ..closed_loop import DISCRETE_STEPS
from ..errors import InputError, NumericalError
from .common import DEVICE_HELP, add_pinn_options, apply_pinn_options, one_thread, parse_sets, write_results


def _check_point_valid(sol, args, meta, w0, mu) -> None:
    """Refuse (InputError naming the Solution's folder, the point and why) to simulate where the
    Solution is not valid on the orbit through w0, unless --allow-invalid (then one warning)."""
    import warnings

    from ..closed_loop.grid.cells import run_validity_problem
    from ..errors import RangeWarning

    problem = run_validity_problem(sol, w0, mu)
    if problem is None:
        return
    names = meta["exo_states"] + meta["exo_params"]
    point = "point (" + ", ".join(f"{n} = {v:g}" for n, v in zip(names, [*w0, *mu])) + ")"
    if not args.allow_invalid:
        raise InputError(
            args.dir,
            point,
            f"the Solution is not valid on this run's orbit: {problem} (pass --allow-invalid to simulate anyway)",
        )
    warnings.warn(
        f"{args.dir}: {point}: the Solution is not valid on this run's orbit: {problem}; "
        "simulated anyway (--allow-invalid)",
        RangeWarning,
        stacklevel=2,
    )


def cmd_simulate(args) -> int:
    """``regsym simulate DIR``: one closed-loop run from the point that --set gives; writes
    summary.json and trace.csv to --out and prints the summary; NumericalError if it diverged."""

    from ..closed_loop.orbit_feedforward import StageFeedforward, orbit_feedforward
    from ..closed_loop.paper_pd import stabilizer_controller
    from ..closed_loop.simulate import check_horizon, simulate
    from ..device import resolve_device
    from ..solution.feedforward import feedforward_on
    from ..solution.loader import load_solution
    from ..symbolic.generated import error_names
    from ..work import simulate_work
    from . import estimated, member
    from .progress import Progress, say_work

    one_thread()
    device = resolve_device(args.device)
    sol = load_solution(args.dir)
    apply_pinn_options(sol, args)
    args.solution_output = getattr(sol, "output", None)  # recorded in summary.json
    meta = sol.gen.meta
    sets = {**sol.gen.family, **parse_sets(args.set)}  # a family parameter left out: the nominal member
    w0 = [sets.pop(n, 0.0) for n in meta["exo_states"]]
    missing = [n for n in meta["exo_params"] if n not in sets]
    if missing:
        raise InputError("--set", ", ".join(missing), "required (e.g. --set Omega=0.75)")
    mu = [sets.pop(n) for n in meta["exo_params"]]
    if sets:
        raise InputError("--set", ", ".join(sets), "not an exosystem state or parameter")
    plant = parse_sets(args.plant_set, "--plant-set")
    other = [n for n in plant if n not in sol.gen.family]
    if other:
        have = ", ".join(sol.gen.family) or "none"
        raise InputError("--plant-set", ", ".join(other), f"not a family parameter of {sol.gen.name} (it has {have})")
    plant_mu = [plant.get(n, v) for n, v in zip(meta["exo_params"], mu)]
    if plant:
        from ..solution.steady import mu_vector

        mu_vector(sol.gen, dict(zip(meta["exo_params"], plant_mu)))  # a member outside the range: a warning
    if sol.gen.discrete:
        return _simulate_sampled(args, sol, w0, mu, plant)
    if args.steps is not None:
        raise InputError("--steps", str(args.steps), f"{sol.gen.name} is in continuous time: its horizon is --T")
    if not (args.T > 0 and args.dt > 0):
        raise InputError("--T/--dt", f"{args.T}/{args.dt}", "must be positive")
    work = simulate_work(check_horizon(args.T, args.dt))
    work.check(f"--T {args.T:g} --dt {args.dt:g}", force=args.force)
    if estimated.wanted(args):  # Omega unknown: refuse a Solution for one Omega before anything else
        from ..closed_loop.simulate_estimated import estimator_for

        estimator_for(sol, args.dir)
    _check_point_valid(sol, args, meta, w0, mu)
    L = _lqr(args, sol, mu)
    say_work(work)
    progress = Progress("simulate")
    if member.wanted(args):  # the plant's member unknown, estimated online
        refused = {"--estimate-omega": estimated.wanted(args), "--device": device.type != "cpu"}
        refused["--stabilizer"] = args.stabilizer != "lqr"
        for flag, given in refused.items():
            if given:
                raise InputError(flag, "--estimate-member", "not with an estimated member (the LQR, on the CPU)")
        return member.run(args, sol, L, w0, mu, plant_mu, _write_run, progress=progress)
    if estimated.wanted(args):  # Omega unknown, estimated online
        if device.type != "cpu":
            raise InputError("--device", args.device, "--estimate-omega runs on the CPU only")
        if plant:
            raise InputError("--plant-set", ", ".join(plant), "not with --estimate-omega (one member for both)")
        return estimated.run(args, sol, L, w0, mu, write_results, progress=progress)
    every = max(1, int(round(0.05 / args.dt)))
    if sol.gen.one_tone:
        ff, _ = orbit_feedforward(sol, [w0], [mu], args.T, args.dt)  # w(t) is exogenous: computed once
    else:  # several tones: the Solution itself at every RK4 stage, a chunk of them per call
        ff = StageFeedforward(sol)
    ff = feedforward_on(ff, device)
    ctl = stabilizer_controller(args.stabilizer, sol.gen, ff)
    res = simulate(
        sol.gen,
        ff,
        L.K,
        [w0],
        [mu],
        T=args.T,
        dt=args.dt,
        record_every=every,
        controller=ctl,
        plant_mu=[plant_mu] if plant else None,
        device=device,
        progress=progress,
    )
    e_names = error_names(meta)
    summary = {
        "model": sol.gen.name,
        "solution": sol.kind,
        "w0": w0,
        "mu": mu,
        "T": args.T,
        "dt": args.dt,
        "diverged": bool(res.diverged[0]),
        "t_end": float(res.t_end[0]),
        "reason": res.reason[0],
        "mean_abs_error": {n: (None if res.diverged[0] else float(v)) for n, v in zip(e_names, res.mean_abs_error[0])},
        "max_abs_error": {n: float(v) for n, v in zip(e_names, res.max_abs_error[0])},
        "stabilizer": args.stabilizer,
        "lqr": {"q": args.lqr_q, "r": args.lqr_r},
    }
    if plant:  # the plant is another member than the regulator assumes: its error is the mismatch's
        summary["plant_mu"] = plant_mu
        summary["mismatch"] = {n: plant[n] - v for n, v in zip(meta["exo_params"], mu) if n in plant}
        summary["note"] = (
            "the plant runs at another member of the family than the regulator assumes: the error does "
            "not vanish; it is the mismatch's, not the regulator's"
        )
    _write_run(args, summary, res, "t", e_names, meta["inputs"])
    if res.diverged[0]:
        raise NumericalError(f"the closed loop diverged at t = {res.t_end[0]:.2f} s: {res.reason[0]}")
    return 0


def _lqr(args, sol, mu):
    """The run's LQR gain (continuous or discrete time, lqr_gain decides) at the regulator's family
    member, with --lqr-q/--lqr-r or their defaults (set on ``args``, which the summary records)."""
    from ..closed_loop.simulate import LQR_Q, LQR_R, lqr_gain
    from . import estimated

    meta = sol.gen.meta
    args.lqr_q = LQR_Q if args.lqr_q is None else args.lqr_q
    args.lqr_r = LQR_R if args.lqr_r is None else args.lqr_r
    estimated.check_weights(args.lqr_q, meta["states"], "--lqr-q")
    member = {n: v for n, v in zip(meta["exo_params"], mu) if n in sol.gen.family}  # the regulator's member
    return lqr_gain(sol.gen, member or None, q=args.lqr_q, r=args.lqr_r)


def _write_run(args, summary: dict, res, clock: str, e_names, inputs, extra: dict | None = None) -> None:
    """summary.json and trace.csv (a row per recorded sample: ``clock`` (t or k), w1, each error,
    each input, then each ``extra`` column {name: [samples]}) to --out, atomically; the summary
    printed."""
    import io

    extra = extra or {}
    output = getattr(args, "solution_output", None)  # a PINN's values: refined or the network's
    if output is not None:
        summary = {**summary, "solution_output": output}
    buf = io.StringIO()
    buf.write(f"{clock},w1," + ",".join([*e_names, *inputs, *extra]) + "\n")
    assert res.times is not None  # recorded
    for j, t in enumerate(res.times):
        row = [
            t,
            res.traces["w1"][0, j],
            *res.traces["e"][0, j],
            *res.traces["u"][0, j],
            *(v[j] for v in extra.values()),
        ]
        buf.write(",".join(f"{v:.17g}" for v in row) + "\n")
    write_results(Path(args.out), {"summary.json": json.dumps(summary, indent=2) + "\n", "trace.csv": buf.getvalue()})
    print(json.dumps(summary) if args.json else f"wrote {args.out}: mean |e| = {summary['mean_abs_error']}")


def _simulate_sampled(args, sol, w0, mu, plant) -> int:
    """``regsym simulate`` of a discrete-time model: --steps samples of x+ = f under the regulator's
    law with the discrete-time LQR gain (regsym.closed_loop.discrete); the same files as a run by RK4."""

    import numpy as np

    from ..closed_loop.discrete import simulate_discrete
    from ..symbolic.generated import error_names
    from . import estimated

    meta = sol.gen.meta
    refused = {
        "--T/--dt": args.T != 30.0 or args.dt != 0.01,
        "--estimate-omega": estimated.wanted(args),
        "--estimate-member": bool(getattr(args, "estimate_member", False)),
        "--plant-set": bool(plant),
        "--stabilizer": args.stabilizer != "lqr",
        "--device": args.device != "cpu",
    }
    for flag, given in refused.items():
        if given:
            raise InputError(
                flag, "discrete time", f"{sol.gen.name} runs one step per sample (--steps, the LQR stabilizer, the CPU)"
            )
    steps = DISCRETE_STEPS if args.steps is None else args.steps
    if not (isinstance(steps, int) and steps > 0):
        raise InputError("--steps", str(steps), "must be a whole number of samples, at least 1")
    from ..work import simulate_work

    simulate_work(steps).check(f"--steps {steps}", force=args.force)
    _check_point_valid(sol, args, meta, w0, mu)
    L = _lqr(args, sol, mu)
    res = simulate_discrete(sol, L.K, w0, mu, steps=steps)
    e_names = error_names(meta)
    summary = {
        "model": sol.gen.name,
        "solution": sol.kind,
        "time": "discrete",
        "w0": w0,
        "mu": mu,
        "steps": steps,
        "diverged": bool(res.diverged[0]),
        "steps_done": int(res.t_end[0]),
        "reason": res.reason[0],
        "mean_abs_error": {n: (None if res.diverged[0] else float(v)) for n, v in zip(e_names, res.mean_abs_error[0])},
        "max_abs_error": {n: (float(v) if np.isfinite(v) else None) for n, v in zip(e_names, res.max_abs_error[0])},
        "stabilizer": "lqr",
        "lqr": {
            "q": args.lqr_q,
            "r": args.lqr_r,
            "closed_loop_eigenvalue_largest_modulus": float(max(abs(L.closed_loop_eigenvalues))),
        },
    }
    _write_run(args, summary, res, "k", e_names, meta["inputs"])
    if res.diverged[0]:
        raise NumericalError(f"the closed loop diverged at step {int(res.t_end[0])}: {res.reason[0]}")
    return 0


def cmd_grid(args) -> int:
    """``regsym grid DIR``: the closed-loop grid (regsym.closed_loop.grid.run.run_grid) written to --out; prints
    its summary."""
    from ..closed_loop.grid.cells import grid_cells
    from ..closed_loop.grid.config import load_grid_config, resolve_time
    from ..closed_loop.grid.output import grid_axes, grid_files
    from ..closed_loop.grid.run import run_grid
    from ..closed_loop.simulate import check_horizon
    from ..device import resolve_device
    from ..solution.loader import load_solution
    from ..work import grid_work
    from .progress import Progress, say_work

    one_thread()
    device = resolve_device(args.device)
    sol = load_solution(args.dir)
    apply_pinn_options(sol, args)
    if args.reference not in (None, "orbit"):
        raise InputError("--reference", args.reference, "only 'orbit' is supported")
    if args.bounded and args.reference != "orbit":
        raise InputError(
            "--bounded",
            "--reference",
            "needs --reference orbit (the cells without a feasible steady state get the best bounded trajectory)",
        )
    if args.bounded:
        sol.gen.require_continuous("--bounded (the best bounded trajectory of a cell's orbit)")
        sol.gen.require_one_tone("--bounded (the best bounded trajectory of a cell's orbit)")
        if sol.gen.family:
            raise InputError("--bounded", args.dir, "not for a model with a family (its trajectory takes Omega only)")
    cfg = load_grid_config(args.config, axes=grid_axes(sol, args.reference), family=list(sol.gen.family))
    cfg = resolve_time(cfg, sol.gen, args.config or "defaults")  # discrete time: its samples, saved as run
    steps = cfg.sim.steps
    n_cells = len(grid_cells(sol.gen, cfg))
    work = grid_work(n_cells, steps, "samples") if steps else grid_work(n_cells, check_horizon(cfg.sim.T, cfg.sim.dt))
    work.check(str(args.config or f"the default grid axes of {args.dir}"), force=args.force)
    say_work(work)
    progress = Progress("grid")
    result = run_grid(
        sol.gen,
        sol,
        cfg,
        reference=args.reference,
        training_points=sol.training_points(),
        invalid="warn" if args.allow_invalid else "skip",
        where=str(args.dir),
        device=device,
        progress=progress,
    )
    if args.bounded:
        from ..closed_loop.grid.bounded import fill_bounded_cells

        result = fill_bounded_cells(sol.gen, result, cfg, progress=progress)
    write_results(Path(args.out), grid_files(result, cfg, str(args.dir), args.reference, args.bounded))
    print(json.dumps(result["summary"]))
    return 0


def cmd_report(args) -> int:
    """``regsym report DIR``: figures and report.md in DIR/report/ (regsym.closed_loop.report.make_report)."""
    from ..closed_loop.report import make_report

    one_thread()
    path = make_report(Path(args.dir), reference_grid=Path(args.reference_grid) if args.reference_grid else None)
    print(f"wrote {path}")
    return 0


def add_closed_loop_commands(sub) -> None:
    """Add the report, simulate and grid subcommands to ``sub``."""
    from .common import FORCE_HELP
    from .estimated import add_flags, weights
    from .member import add_flags as add_member_flags

    force_help = f"{FORCE_HELP}; and run past the work limits of docs/budgets.md"

    rp = sub.add_parser("report", help="figures and a results table from a grid folder")
    rp.add_argument("dir", help="a grid folder (regsym grid ... --out DIR)")
    rp.add_argument("--reference-grid", default=None, help="a grid folder made with --reference orbit")
    rp.set_defaults(func=cmd_report)

    sm = sub.add_parser("simulate", help="one closed-loop run of the full plant")
    sm.add_argument("dir", help="the Solution folder whose steady state the controller tracks")
    sm.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="w1=..., Omega=...; a family parameter (default: its nominal value) sets the member of both the "
        "regulator and the plant",
    )
    sm.add_argument(
        "--plant-set",
        action="append",
        metavar="NAME=VALUE",
        help="a family parameter of the plant alone (a member other than the regulator assumes: a mismatch)",
    )
    sm.add_argument("--T", type=float, default=30.0, help="the horizon in seconds (default 30)")
    sm.add_argument("--dt", type=float, default=0.01, help="the RK4 step in seconds (default 0.01)")
    sm.add_argument(
        "--steps",
        type=int,
        default=None,
        help=f"a discrete-time model (time = 'discrete'): the number of samples to run (default {DISCRETE_STEPS}); "
        "its --T and --dt do not apply",
    )
    sm.add_argument(
        "--lqr-q",
        type=weights,
        default=None,
        help="LQR state weight: one number, or one per state comma-separated "
        "(default regsym.closed_loop.simulate.LQR_Q)",
    )
    sm.add_argument(
        "--lqr-r", type=float, default=None, help="LQR input weight (default regsym.closed_loop.simulate.LQR_R)"
    )
    sm.add_argument(
        "--stabilizer",
        default="lqr",
        help="lqr | paper | paper-relative (regsym.closed_loop.paper_pd.STABILIZERS): u = c + K (x - pi) "
        "with the LQR gain (default), or the paper's section V law "
        "as printed / damping relative to the steady state (docs/closed-loop.md)",
    )
    sm.add_argument("--json", action="store_true", help="print the run's summary as JSON")
    sm.add_argument(
        "--allow-invalid",
        action="store_true",
        help="run the Solution where it is not valid (outside its region, or its error estimate above tol): "
        "a warning instead of a refusal",
    )
    sm.add_argument("--device", default="cpu", help=DEVICE_HELP)
    sm.add_argument("--out", required=True, help="the folder to write (trajectory, summary, config)")
    sm.add_argument("--force", action="store_true", help=force_help)
    add_flags(sm)
    add_member_flags(sm)
    add_pinn_options(sm)
    sm.set_defaults(func=cmd_simulate)

    gr = sub.add_parser("grid", help="the paper's grid of closed-loop runs over w1(0) x Omega")
    gr.add_argument("dir", help="the Solution folder the grid's controllers track")
    gr.add_argument(
        "--config",
        default=None,
        help="a grid config TOML: axes, horizon, stabilizer (docs/closed-loop.md; default: the paper's grid)",
    )
    gr.add_argument("--reference", default=None, help="orbit: grid the exact reference instead")
    gr.add_argument(
        "--bounded",
        action="store_true",
        help="with --reference orbit: cells without a feasible steady state get the best bounded "
        "trajectory (regsym.solution.baseline.bounded) instead of no value",
    )
    gr.add_argument(
        "--allow-invalid",
        action="store_true",
        help="simulate cells where the Solution is not valid (outside its region, or its error "
        "estimate above tol or unknown) too; without it they are not simulated (valid: false, with "
        "the reason) and one warning counts them",
    )
    gr.add_argument("--device", default="cpu", help=DEVICE_HELP)
    gr.add_argument("--out", required=True, help="the grid folder to write (cells.csv, summary.json, ...)")
    gr.add_argument("--force", action="store_true", help=force_help)
    add_pinn_options(gr)
    gr.set_defaults(func=cmd_grid)
