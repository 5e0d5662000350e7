"""Solver subcommands (baseline, eval); registered by regsym.cli. Parse, call, print."""
from __future__ import annotations

import csv
import json
from pathlib import Path

from .errors import InputError, NumericalError

METHODS = ("taylor", "orbit", "disc")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise InputError("--order", "order", f"must be a positive integer, got {text!r}") from None
    if v < 1:
        raise InputError("--order", "order", f"must be a positive integer, got {text!r}")
    return v


def cmd_baseline(args) -> int:
    from .cli import _sets
    from .generated import load_generated

    if args.method not in METHODS:
        raise InputError("--method", args.method, f"unknown method (choose from {', '.join(METHODS)})")
    sets = _sets(args.set)
    gen = load_generated(args.model)
    missing = [p for p in gen.meta["exo_params"] if p not in sets]
    if missing:
        raise InputError("--set", ", ".join(missing), "required for a baseline (e.g. --set Omega=0.75)")
    if args.radius is not None and not args.radius > 0:
        raise InputError("--radius", "radius", f"must be positive, got {args.radius}")
    if args.method == "taylor":
        from .baseline.taylor import solve_taylor

        sol = solve_taylor(gen, order=_positive_int(args.order or "7"), mu=sets, radius=args.radius,
                           formulation=args.formulation)
        summary = {"order": sol.config["order"], "residual_on_circles": sol.metrics["residual_on_circles"][
            str(sol.config["order"])]}
    elif args.method == "orbit":
        from .baseline.orbit import solve_orbit

        if args.radius is None:
            raise InputError("--radius", "radius", "required for --method orbit")
        sol = solve_orbit(gen, radius=args.radius, mu=sets, formulation=args.formulation)
        summary = {k: sol.metrics[k] for k in ("harmonics", "residual_nodes", "residual_offgrid", "feasible")}
        if not sol.metrics["feasible"]:
            raise NumericalError(f"no feasible steady state on the orbit r = {args.radius}: "
                                 f"{sol.metrics['infeasible_reason']}")
    else:
        from .baseline.disc import solve_disc

        if args.radius is None:
            raise InputError("--radius", "radius", "required for --method disc")
        sol = solve_disc(gen, radius=args.radius, mu=sets, formulation=args.formulation)
        summary = {k: sol.metrics[k] for k in ("radial_nodes", "harmonics", "interpolation_error",
                                               "feasible_fraction", "max_orbit_residual")}
        if not sol.metrics["converged"]:
            raise NumericalError(f"disc collocation did not converge radially (interpolation error "
                                 f"{sol.metrics['interpolation_error']:.3g})")
    folder = sol.save(Path(args.out))
    print(json.dumps({"out": str(folder), "kind": sol.kind, "seconds": round(sol.stats["seconds"], 3), **summary}))
    return 0


def read_points(path: Path, names: list[str]):
    import numpy as np

    if not path.is_file():
        raise InputError(path, "file", "no such points file")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        header = reader.fieldnames or []
        missing = [n for n in names if n not in header]
        if missing:
            raise InputError(path, "header", f"lacks column(s) {', '.join(missing)} (need {','.join(names)})")
        extra = [h for h in header if h not in names]
        if extra:
            raise InputError(path, "header", f"unknown column(s) {', '.join(extra)} (need {','.join(names)})")
        rows = []
        for i, row in enumerate(reader, start=2):
            try:
                rows.append([float(row[n]) for n in names])
            except (TypeError, ValueError):
                raise InputError(path, f"line {i}", f"not a number in {row}") from None
    if not rows:
        raise InputError(path, "rows", "no points")
    return np.array(rows)


def cmd_eval(args) -> int:
    import numpy as np

    from .solution import load_solution, steady_state

    sol = load_solution(args.dir)
    meta = sol.gen.meta
    names = meta["exo_states"] + meta["exo_params"]
    pts = read_points(Path(args.points), names)
    nw = len(meta["exo_states"])
    ss = steady_state(sol, pts[:, :nw], pts[:, nw:])
    points = []
    for i in range(len(pts)):
        p = {n: float(pts[i, k]) for k, n in enumerate(names)}
        valid = bool(ss["valid"][i])
        p["valid"] = valid
        for n in meta["states"] + meta["inputs"]:
            v = float(ss[n][i])
            p[n] = v if valid and np.isfinite(v) else None
        p["feasible"] = bool(ss["feasible"][i]) if valid else False
        if not valid:
            p["reason"] = f"outside the region this {sol.kind} Solution is valid for ({sol.describe_validity()})"
        points.append(p)
    out = {"model": sol.gen.name, "kind": sol.kind, "points": points}
    if args.json:
        print(json.dumps(out))
    else:
        for p in points:
            print(p)
    return 0


def cmd_train(args) -> int:
    import sys

    from .generated import load_generated
    from .pinn.config import load_config
    from .pinn.train import train

    cfg = load_config(args.config, **{"optim.epochs": args.epochs, "optim.seed": args.seed})
    gen = load_generated(args.model)
    try:
        from tqdm import tqdm
        bar = tqdm(total=cfg["optim"]["epochs"], desc="train", file=sys.stderr)
    except ImportError:  # tqdm is optional: plain lines instead
        bar = None

    def progress(h):
        if bar is not None:
            bar.set_postfix(loss=f"{h['loss']:.3e}", lr=f"{h.get('lr', 0):.1e}", phase=h["phase"])
            bar.update(1 if h["phase"] == "adam" else 0)
        else:
            print(json.dumps(h), file=sys.stderr, flush=True)

    try:
        sol = train(gen, cfg, out=Path(args.out), resume=Path(args.resume) if args.resume else None,
                    progress=progress)
    except KeyboardInterrupt:
        print(f"\ninterrupted: the last completed epoch is saved in {args.out} (continue with --resume {args.out})",
              file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    print(json.dumps({"out": args.out, "seconds": round(sol.stats["seconds"], 2), **sol.metrics}))
    return 0


def cmd_compare(args) -> int:
    from .compare import compare, markdown
    from .solution import load_solution

    result = compare(load_solution(args.dir), load_solution(args.reference))
    print(json.dumps(result) if args.json else markdown(result))
    return 0


def add_solver_commands(sub) -> None:
    t = sub.add_parser("train", help="train the PINN operator solver")
    t.add_argument("model")
    t.add_argument("--config", default=None, help="TOML file (see configs/)")
    t.add_argument("--epochs", type=int, default=None)
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--resume", default=None, help="continue the training saved in this folder")
    t.add_argument("--out", required=True)
    t.set_defaults(func=cmd_train)

    c = sub.add_parser("compare", help="errors of a Solution against a reference Solution")
    c.add_argument("dir")
    c.add_argument("--reference", required=True)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_compare)

    b = sub.add_parser("baseline", help="solve the regulator equations by a classical method")
    b.add_argument("model")
    b.add_argument("--method", required=True, help="taylor | orbit | disc")
    b.add_argument("--set", action="append", metavar="NAME=VALUE", help="exosystem parameter (required)")
    b.add_argument("--radius", type=float, default=None, help="orbit/disc radius (Taylor: validity radius)")
    b.add_argument("--order", default=None, help="Taylor order (default 7)")
    b.add_argument("--formulation", default=None)
    b.add_argument("--out", required=True, help="Solution folder to write")
    b.set_defaults(func=cmd_baseline)

    e = sub.add_parser("eval", help="evaluate any Solution at points from a CSV")
    e.add_argument("dir")
    e.add_argument("--points", required=True)
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_eval)
