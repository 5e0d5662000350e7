"""Solution subcommands (baseline, eval, compare, export); registered by regsym.cli.main. Parse, call, print."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

from ..errors import InputError, NumericalError, RangeWarning
from .common import ANCHOR_HELP, add_pinn_options, apply_pinn_options, json_safe, parse_sets, positive_int, read_points


def cmd_baseline(args) -> int:
    """``regsym baseline MODEL --method taylor|orbit|disc``: solve and save the Solution to --out
    (exit 3, nothing saved, where the method finds it not usable: Method.failure)."""
    from ..solution.baseline.methods import method
    from ..symbolic.generated import load_generated

    m = method(
        args.method,
        order=None if args.order is None else positive_int(args.order),
        solver=args.solver,
        bounded=args.bounded,
    )
    sets = parse_sets(args.set)
    gen = load_generated(args.model)
    missing = [p for p in gen.meta["exo_params"] if p not in sets and p not in gen.family]  # a member: nominal
    if missing:
        raise InputError("--set", ", ".join(missing), f"required for a baseline (e.g. --set {missing[0]}=VALUE)")
    radius = parse_radius(args.radius, several=m.name == "torus" or (m.name == "taylor" and not gen.one_tone))
    sol = m.solve(gen, sets, radius=radius, formulation=args.formulation, anchor=args.anchor)
    why = m.failure(sol)
    if why is not None:
        raise NumericalError(why)
    folder = sol.save(Path(args.out))
    head = {"out": str(folder), "kind": sol.kind, "seconds": round(sol.stats["seconds"], 3)}
    print(json.dumps({**head, **m.summary(sol)}))
    return 0


def parse_radius(text: str | None, *, several: bool):
    """--radius: None, one positive number, or (``several``: the torus, a Taylor series of several
    tones) a comma-separated list of them."""
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) > 1 and not several:
        raise InputError(
            "--radius",
            "radius",
            f"{text!r}: one radius (one per tone for the torus method, and for a Taylor series of several tones)",
        )
    values = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise InputError("--radius", "radius", f"{p!r} is not a number") from None
        if not (math.isfinite(v) and (v > 0 or (several and v == 0))):
            why = "positive (0, a tone at rest, only among several)" if several else "positive"
            raise InputError("--radius", "radius", f"must be {why}, got {p}")
        values.append(v)
    return values if several else values[0]


def cmd_eval(args) -> int:
    """``regsym eval DIR --points FILE``: the steady state, validity, feasibility and error
    estimate at each point, printed (JSON with --json) as it is computed, EVAL_CHUNK points at a
    time (regsym.work: the memory does not grow with the points; more than EVAL_MAX_POINTS
    need --force)."""
    import sys

    import numpy as np

    from ..solution.loader import load_solution
    from ..solution.pinn.solution import PINNSolution, orbit_key
    from ..work import EVAL_CHUNK, eval_work
    from .progress import Progress, say_work

    sol = load_solution(args.dir)
    if args.tol is not None:
        if not (args.tol > 0 and np.isfinite(args.tol)):
            raise InputError("--tol", "tol", f"must be a positive number, got {args.tol}")
        sol.tol = args.tol
    apply_pinn_options(sol, args)
    meta = sol.gen.meta
    names = meta["exo_states"] + meta["exo_params"]
    pts = read_points(Path(args.points), names)
    orbits = None
    if isinstance(sol, PINNSolution) and sol.checks_orbits:
        nw = len(meta["exo_states"])
        inside = sol.in_domain(pts[:, :nw], pts[:, nw:]) if len(pts) else np.zeros(0, dtype=bool)
        orbits = len({orbit_key(p[:nw], p[nw:]) for p in pts[inside]})
    work = eval_work(len(pts), orbits)
    work.check(args.points, force=args.force)
    say_work(work)
    progress = Progress("eval")
    out = sys.stdout
    if args.json:
        output = f', "output": {json.dumps(sol.output)}' if isinstance(sol, PINNSolution) else ""
        out.write(f'{{"model": {json.dumps(sol.gen.name)}, "kind": {json.dumps(sol.kind)}{output}, "points": [')
    estimated = False
    for start in range(0, len(pts), EVAL_CHUNK):
        points, est = _eval_points(sol, pts[start : start + EVAL_CHUNK], names)
        estimated = est is not None
        if args.json:
            out.write(", " if start else "")
            out.write(", ".join(json.dumps(json_safe(p), allow_nan=False) for p in points))
        else:
            out.write("".join(f"{p}\n" for p in points))
        progress({"phase": "evaluation", "point": start + len(points), "of": len(pts)})
    if args.json:
        out.write("]" + (f', "tol": {json.dumps(json_safe(sol.tol), allow_nan=False)}' if estimated else "") + "}\n")
    out.flush()
    return 0


def _eval_points(sol, pts, names: list) -> tuple[list[dict], Any]:
    """eval's record of each point of ``pts`` [N, len(names)] and the error estimates (None where
    the Solution carries none); the reasons asked only of the points that are not valid."""
    import numpy as np

    from ..solution.protocol import steady_state

    meta = sol.gen.meta
    nw = len(meta["exo_states"])
    ss = steady_state(sol, pts[:, :nw], pts[:, nw:])
    bad = np.nonzero(~np.asarray(ss["valid"], dtype=bool))[0]
    reasons = dict(zip(bad.tolist(), sol.invalid_reason(pts[bad, :nw], pts[bad, nw:]) if len(bad) else []))
    est = sol.error_estimate(pts[:, :nw], pts[:, nw:])
    points = []
    for i in range(len(pts)):
        p: dict[str, Any] = {n: float(pts[i, k]) for k, n in enumerate(names)}
        valid = bool(ss["valid"][i])
        p["valid"] = valid
        for n in meta["states"] + meta["inputs"]:
            v = float(ss[n][i])
            p[n] = v if valid and np.isfinite(v) else None
        # feasibility (input bounds) is known only where a steady state was reached; existence and
        # accuracy are validity, with the reason below
        p["feasible"] = bool(ss["feasible"][i]) if valid else None
        if est is not None:
            p["error_estimate"] = float(est[i]) if np.isfinite(est[i]) else None
        if not valid:
            p["reason"] = reasons[i] or "non-finite steady state"
        points.append(p)
    return points, est


def cmd_compare(args) -> int:
    """``regsym compare DIR``: errors against --reference, or without it against orbit
    collocation on held-out orbits; printed as markdown or JSON."""
    from ..solution.compare import compare, compare_held_out, markdown, markdown_held_out
    from ..solution.loader import load_solution
    from ..solution.pinn.solution import PINNSolution

    sol = load_solution(args.dir)
    apply_pinn_options(sol, args)
    output = {"solution_output": sol.output} if isinstance(sol, PINNSolution) else {}  # its values: refined or not
    if args.reference is None:
        result = {**compare_held_out(sol), **output}
        print(json.dumps(result) if args.json else markdown_held_out(result))
        return 0
    result = {**compare(sol, load_solution(args.reference)), **output}
    print(json.dumps(result) if args.json else markdown(result))
    return 0


def cmd_export(args) -> int:
    """``regsym export DIR --format c|torch|casadi``: the exported regulator and controller in --out."""
    from ..export import export
    from ..solution.loader import load_solution
    from ..solution.pinn.solution import PINNSolution

    sol = load_solution(args.dir)
    if isinstance(sol, PINNSolution) and sol.error_map is None:  # trained without validation
        problem = (
            "the PINN has no error map (trained with validation.enabled = false), so its error is unknown "
            "everywhere: exported, it would be a controller no measurement vouches for"
        )
        if not args.allow_invalid:
            raise InputError(args.dir, "error_map", f"{problem}; train with validation, or pass --allow-invalid")
        warnings.warn(f"{args.dir}: {problem}; exported anyway (--allow-invalid)", RangeWarning, stacklevel=2)
    out = export(sol, Path(args.out), args.format, precision=args.precision)
    print(f"wrote {out}")
    return 0


def add_export_command(sub) -> None:
    """Add the export subcommand to ``sub``."""
    ex = sub.add_parser("export", help="the learned regulator and controller as C, torch.export or CasADi")
    ex.add_argument("dir", help="a Solution folder (a PINN, or an orbit Solution for --format casadi)")
    ex.add_argument("--format", required=True, help="c | torch | casadi (regsym.export.FORMATS)")
    ex.add_argument("--out", required=True, help="the folder to write (written whole or not at all)")
    ex.add_argument(
        "--precision",
        default="float64",
        help="float64 | float32: the C network's arithmetic (float32: about twice as fast, about 1e-6 relative)",
    )
    ex.add_argument(
        "--allow-invalid",
        action="store_true",
        help="export a PINN that has no error map (trained without validation), with a warning",
    )
    ex.set_defaults(func=cmd_export)


def add_solver_commands(sub) -> None:
    """Add the compare, baseline and eval subcommands to ``sub``."""
    c = sub.add_parser(
        "compare",
        help="errors of every state and input against a reference Solution, "
        "or (no --reference) against orbit collocation on held-out orbits",
    )
    c.add_argument("dir", help="the Solution folder to check")
    c.add_argument(
        "--reference", default=None, help="a second Solution folder to compare with (default: orbit collocation)"
    )
    c.add_argument("--json", action="store_true", help="print the comparison as JSON instead of a table")
    add_pinn_options(c)
    c.set_defaults(func=cmd_compare)

    b = sub.add_parser("baseline", help="solve the regulator equations by a classical method")
    b.add_argument("model", help="a derived model's name (generated/NAME/)")
    b.add_argument("--method", required=True, help="taylor | orbit | disc | torus (several tones: torus, taylor)")
    b.add_argument("--set", action="append", metavar="NAME=VALUE", help="exosystem parameter (required)")
    b.add_argument(
        "--radius",
        default=None,
        help="orbit/disc radius (Taylor: validity radius); several tones (torus, Taylor): one per tone, "
        "R1,R2 (torus: 0 for a tone at rest)",
    )
    b.add_argument("--order", default=None, help="Taylor order (default 7)")
    b.add_argument("--formulation", default=None, help="general or reduced unknowns (default: the model's default)")
    b.add_argument("--anchor", default="refuse", help=ANCHOR_HELP)
    b.add_argument(
        "--solver",
        default="newton",
        help="orbit/disc: newton (default) or ipopt (the same collocation as an NLP; docs/baselines.md)",
    )
    b.add_argument(
        "--bounded",
        action="store_true",
        help="orbit with --solver ipopt: the best periodic trajectory within the input bounds where "
        "exact regulation is infeasible (regsym.solution.baseline.bounded)",
    )
    b.add_argument("--out", required=True, help="Solution folder to write")
    b.set_defaults(func=cmd_baseline)

    e = sub.add_parser("eval", help="evaluate any Solution at points from a CSV")
    e.add_argument("dir", help="a Solution folder (any kind)")
    e.add_argument(
        "--points", required=True, help="a CSV file with a column per exosystem state and parameter (w1,w2,Omega)"
    )
    e.add_argument(
        "--tol",
        type=float,
        default=None,
        help="a PINN's points whose estimated error exceeds this are not valid (default: its training's, 1e-4)",
    )
    add_pinn_options(e, estimator=True)
    e.add_argument("--json", action="store_true", help="print JSON instead of CSV")
    e.add_argument(
        "--force", action="store_true", help="evaluate more points than the limit of docs/budgets.md (EVAL_MAX_POINTS)"
    )
    e.set_defaults(func=cmd_eval)
