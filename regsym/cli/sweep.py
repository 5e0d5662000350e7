"""The ``regsym sweep`` subcommand; registered by regsym.cli.main. Parse, call regsym.sweep.run, print."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError


def cmd_sweep(args) -> int:
    """``regsym sweep FILE --out DIR``: run the sweep's jobs on Dask and print a JSON summary;
    the first failure is raised after the table is written."""
    from ..sweep.run import failure, run_sweep

    for flag, v in (("--workers", args.workers), ("--threads", args.threads)):
        if v is not None and v < 1:
            raise InputError(flag, v, "must be a positive integer")
    rows = run_sweep(args.sweep, args.out, scheduler=args.scheduler, workers=args.workers, threads=args.threads or 1)
    ok = sum(r["status"] == "ok" for r in rows)
    print(
        json.dumps(
            {
                "out": args.out,
                "jobs": len(rows),
                "ok": ok,
                "computed": sum(r["this_run"] == "computed" for r in rows),
                "skipped": sum(r["this_run"] == "skipped" for r in rows),
                "table": str(Path(args.out) / "table.csv"),
            }
        )
    )
    exc = failure(rows, Path(args.out))
    if exc is not None:
        raise exc
    return 0


def add_sweep_command(sub) -> None:
    """Add the sweep subcommand to ``sub``."""
    s = sub.add_parser(
        "sweep",
        help="independent train/baseline/grid jobs on Dask, one table of their "
        "figures; a rerun skips finished jobs (docs/sweep.md)",
    )
    s.add_argument("sweep", help="the sweep file (TOML: one [[job]] table per job)")
    s.add_argument("--out", required=True, help="the sweep's folder: jobs/NAME, records/, table.csv, table.json")
    s.add_argument(
        "--scheduler",
        default=None,
        help="a Dask scheduler's address (default: a LocalCluster of worker processes on this machine)",
    )
    s.add_argument(
        "--workers",
        type=int,
        default=None,
        help="LocalCluster workers (default: the cores divided by --threads, at most the jobs to run)",
    )
    s.add_argument("--threads", type=int, default=None, help="torch threads per job (default 1)")
    s.set_defaults(func=cmd_sweep)
