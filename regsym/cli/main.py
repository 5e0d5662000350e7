"""The ``regsym`` command: parse, call the library, print or write. No numerics here."""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from ..errors import InputError, NumericalError, RangeWarning
from .common import FORCE_HELP, cli_message, parse_sets

# the kind of output each command writes to its --out folder (regsym.fsutil)
OUT_KINDS = {"baseline": "solution", "train": "solution", "simulate": "simulate", "grid": "grid", "export": "export"}

# one example per command, at the end of its --help (on the default model, in the order of a first session)
EXAMPLES = {
    "derive": "regsym derive helicopter",
    "trim": "regsym trim helicopter --set Omega=1",
    "baseline": "regsym baseline helicopter --method orbit --radius 2 --set Omega=1 --out runs/orbit",
    "train": "regsym train helicopter --out runs/pinn",
    "eval": "regsym eval runs/pinn --points points.csv   # points.csv: w1,w2,Omega then a row per point",
    "compare": "regsym compare runs/pinn --reference runs/orbit",
    "simulate": "regsym simulate runs/pinn --set w1=2 --set Omega=1 --out runs/sim",
    "grid": "regsym grid runs/pinn --out runs/grid",
    "report": "regsym report runs/grid",
    "export": "regsym export runs/pinn --format c --out runs/c",
    "sweep": "regsym sweep configs/sweep_pendulum.toml --out runs/sweep",
}


def cmd_derive(args) -> int:
    """``regsym derive MODEL``: derive the regulator equations and write generated/MODEL/; exit 0."""
    import time

    from ..symbolic.codegen import check_generated_target, write_generated
    from ..symbolic.derive import derive
    from ..symbolic.model import load_model

    t0 = time.perf_counter()
    model = load_model(args.model)
    check_generated_target(model, force=args.force)  # before the (slow) derivation
    eqs = derive(model)
    folder = write_generated(eqs, force=args.force)
    rows = ", ".join(f"{f.name}: {len(f.rows)} rows in {len(f.sigma)} unknowns" for f in eqs.formulations())
    print(f"wrote {folder} ({rows}) in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_trim(args) -> int:
    """``regsym trim MODEL``: print the steady state at w = 0 (JSON with --json); exit 0."""
    from ..solution.steady import trim
    from ..symbolic.generated import load_generated

    gen = load_generated(args.model)
    result = trim(gen, parse_sets(args.set), formulation=args.formulation, anchor=args.anchor)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>10} = {v}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``regsym`` argument parser: derive and trim here, the other subcommands from the
    modules of regsym.cli."""
    from .. import __version__

    p = argparse.ArgumentParser(
        prog="regsym",
        description="Nonlinear output regulation toolchain: derive the regulator equations of a symbolic "
        "plant, solve them (classical methods, a PINN operator), close the loop.",
        epilog="a first session: regsym derive helicopter; regsym train helicopter --out runs/pinn; "
        "regsym grid runs/pinn --out runs/grid; regsym report runs/grid",
    )
    p.add_argument("--version", action="version", version=f"regsym {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("derive", help="derive regulator equations and write generated/MODEL/")
    d.add_argument("model", help="a model name (models/NAME.py) or the path of a model file")
    d.add_argument(
        "--force",
        action="store_true",
        help="replace generated/MODEL even if it was derived from another model file of that name",
    )
    d.set_defaults(func=cmd_derive)

    t = sub.add_parser("trim", help="steady state at w = 0")
    t.add_argument("model", help="a derived model's name (generated/NAME/; run regsym derive first)")
    t.add_argument("--set", action="append", metavar="NAME=VALUE", help="exosystem parameter value")
    t.add_argument("--formulation", default=None, help="general or reduced (default: the model's default)")
    t.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    t.add_argument(
        "--anchor",
        default="refuse",
        help="where the trim is not unique: refuse (default, exit 3) "
        "or min-norm (the trim of least norm; regsym.solution.solvability)",
    )
    t.set_defaults(func=cmd_trim)

    from .closed_loop import add_closed_loop_commands
    from .solvers import add_export_command, add_solver_commands
    from .sweep import add_sweep_command
    from .train import add_train_command

    add_export_command(sub)  # in this order: regsym --help lists them so
    add_closed_loop_commands(sub)  # report, simulate, grid
    add_train_command(sub)
    add_solver_commands(sub)  # compare, baseline, eval
    add_sweep_command(sub)
    for name, command in sub.choices.items():
        command.epilog = f"example:\n  {EXAMPLES[name]}"
        command.formatter_class = argparse.RawDescriptionHelpFormatter  # the example's line as written
    for name in (*OUT_KINDS, "report"):  # every command that writes a folder takes --force
        if name in sub.choices:
            try:
                sub.choices[name].add_argument("--force", action="store_true", help=FORCE_HELP)
            except argparse.ArgumentError:  # the command declares --force itself
                pass
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """RangeWarnings as one 'regsym: warning:' line each, once per message (solvers call each other)."""
    if issubclass(category, RangeWarning):
        if str(message) not in _shown:
            _shown.add(str(message))
            print(f"regsym: warning: {message}", file=sys.stderr)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


_default_showwarning = warnings.showwarning
_shown: set = set()


def _one_line(text: str) -> str:
    """The message on one line (a library's multi-line text, e.g. torch.load's, joined)."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def main(argv=None) -> int:
    """Run the ``regsym`` command on ``argv`` (default: sys.argv); the exit status: 0 ok, 2 bad
    input or a file error, 3 a numerical failure, 130 interrupted."""
    from ..allocator import keep_freed_memory
    from ..errors import Interrupted
    from ..fsutil import check_output_folder, forcing
    from ..locks import output_lock

    keep_freed_memory()  # torch's large arrays reused, not page-faulted in anew (regsym/allocator.py)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        _shown.clear()
        with warnings.catch_warnings():
            warnings.simplefilter("always", RangeWarning)
            warnings.showwarning = _show_warning
            with forcing(getattr(args, "force", False)):
                if getattr(args, "out", None) is not None and args.command in OUT_KINDS:
                    check_output_folder(args.out, OUT_KINDS[args.command])
                    line = " ".join(map(str, sys.argv[1:] if argv is None else argv))
                    with output_lock(args.out, command=f"regsym {line}"):
                        return args.func(args)  # one writer of --out at a time: a second is refused
                return args.func(args)
    except InputError as exc:
        print(f"regsym: error: {_one_line(cli_message(exc))}", file=sys.stderr)
        return 2
    except NumericalError as exc:
        print(f"regsym: numerical failure: {_one_line(cli_message(exc))}", file=sys.stderr)
        return 3
    except OSError as exc:  # a file or folder that cannot be read or written
        where = exc.filename if exc.filename is not None else "file system"
        print(f"regsym: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        what = f" {exc}" if isinstance(exc, Interrupted) and str(exc) else ""
        print(f"\nregsym: interrupted{what} (output folders are written whole or not at all)", file=sys.stderr)
        return 130
    except RuntimeError as exc:  # Ctrl-C inside a class body being imported (torch's): Python wraps it
        if not _caused_by_interrupt(exc):
            raise
        print("\nregsym: interrupted (output folders are written whole or not at all)", file=sys.stderr)
        return 130


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt lies in ``exc``'s chain of causes (e.g. Python's "Error calling
    __set_name__" RuntimeError, raised when Ctrl-C arrives while a class is being created)."""
    seen = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ if e.__cause__ is not None or e.__suppress_context__ else e.__context__
    return False


if __name__ == "__main__":
    sys.exit(main())
