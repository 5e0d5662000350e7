"""The ``regsym`` command: parse, call the library, print or write. No numerics here."""
from __future__ import annotations

import argparse
import json
import sys

from .errors import InputError, NumericalError


def _sets(items) -> dict:
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise InputError("--set", item, "expected NAME=VALUE")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise InputError("--set", name, f"value {value!r} is not a number") from None
    return out


def cmd_derive(args) -> int:
    import time

    from .codegen import write_generated
    from .derive import derive
    from .model import load_model

    t0 = time.perf_counter()
    model = load_model(args.model)
    eqs = derive(model)
    folder = write_generated(eqs)
    rows = ", ".join(f"{f.name}: {len(f.rows)} rows in {len(f.sigma)} unknowns" for f in eqs.formulations())
    print(f"wrote {folder} ({rows}) in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_trim(args) -> int:
    from .generated import load_generated
    from .steady import trim

    gen = load_generated(args.model)
    result = trim(gen, _sets(args.set), formulation=args.formulation)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>10} = {v}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="regsym", description="Nonlinear output regulation toolchain.")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("derive", help="derive regulator equations and write generated/MODEL/")
    d.add_argument("model")
    d.set_defaults(func=cmd_derive)

    t = sub.add_parser("trim", help="steady state at w = 0")
    t.add_argument("model")
    t.add_argument("--set", action="append", metavar="NAME=VALUE", help="exosystem parameter value")
    t.add_argument("--formulation", default=None, help="general or reduced (default: the model's default)")
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=cmd_trim)

    from .cli_solvers import add_solver_commands

    add_solver_commands(sub)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"regsym: error: {exc}", file=sys.stderr)
        return 2
    except NumericalError as exc:
        print(f"regsym: numerical failure: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
