"""What the ``regsym`` subcommands share: parsing ``--set`` and numbers, reading points files,
strict JSON, writing result folders, the help texts of shared flags, and errors in the command
line's terms (the library names options, not flags: :mod:`regsym.errors`). No numerics here."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from ..errors import InputError, NumericalError, OptionError
from ..infile import regular_file

FORCE_HELP = (
    "replace DIR even if it is not regsym output of this kind: the old folder is moved aside "
    "to DIR.old-<n>, never deleted"
)

DEVICE_HELP = (
    "cpu (default), cuda or auto (cuda where there is one): where the closed loop's tensors live (regsym.device)"
)
ANCHOR_HELP = (
    "where the steady state is not unique (a singular linearisation): refuse (default, exit 3) "
    "or min-norm (the member of least norm; regsym.solution.solvability)"
)

# the flag of each library option an OptionError names (where the command line takes it)
FLAGS = {
    "mu": "--set",
    "method": "--method",
    "bounded": "--bounded",
    "formulation": "--formulation",
    "radius": "--radius",
    "order": "--order",
    "solver": "--solver",
    "anchor": "--anchor",
    "T/dt": "--T/--dt",
    "q": "--lqr-q",
    "r": "--lqr-r",
    "reference": "--reference",
    "device": "--device",
    "noise": "--noise",
    "scheduler": "--scheduler",
    "format": "--format",
    "precision": "--precision",
}
# the flag of an item the library names (every command's output folder is its --out)
ITEM_FLAGS = {"output folder": "--out"}
# the flags that set an error's remedy (option: value) on the command line
REMEDY_FLAGS = {
    ("anchor", "min-norm"): "--anchor min-norm",
    ("invalid", "warn"): "--allow-invalid",
    ("force", True): "--force",
}
# the flags that take an error's remedy's value (option: flag with the value's place), e.g. the
# folder a checkpoint is resumed from
REMEDY_VALUE_FLAGS = {"resume": "regsym train MODEL --resume {}"}


def cli_message(exc: InputError | NumericalError) -> str:
    """The error's message in the command line's terms: the flag instead of the option an
    OptionError names (or of an item such as the output folder), and the flags of its remedy appended."""
    if isinstance(exc, InputError):
        where = FLAGS.get(exc.where, exc.where) if isinstance(exc, OptionError) else exc.where
        text = f"{where}: {ITEM_FLAGS.get(exc.item, exc.item)}: {exc.problem}"
    else:
        text = str(exc)
    flags = [REMEDY_FLAGS[k, v] for k, v in exc.remedy.items() if (k, v) in REMEDY_FLAGS]
    flags += [REMEDY_VALUE_FLAGS[k].format(v) for k, v in exc.remedy.items() if k in REMEDY_VALUE_FLAGS]
    return text + (f" (on the command line: {' '.join(flags)})" if flags else "")


def parse_sets(items, flag: str = "--set") -> dict:
    """{NAME: value} of ``--set NAME=VALUE`` items (finite numbers); errors name ``flag``."""
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise InputError(flag, item, "expected NAME=VALUE")
        try:
            v = float(value)
        except ValueError:
            raise InputError(flag, name, f"value {value!r} is not a number") from None
        if not math.isfinite(v):
            raise InputError(flag, name, f"value {value!r} is not finite")
        out[name.strip()] = v
    return out


def positive_int(text: str) -> int:
    """``--order``'s value as a positive integer."""
    try:
        v = int(text)
    except ValueError:
        raise InputError("--order", "order", f"must be a positive integer, got {text!r}") from None
    if v < 1:
        raise InputError("--order", "order", f"must be a positive integer, got {text!r}")
    return v


def read_points(path: Path, names: list[str]):
    """Points [N, len(names)] from a CSV with a header naming exactly ``names`` (any order).
    InputError naming the file and line for a path that is not a regular file (regsym.infile), a
    binary file, a missing, unknown or repeated column, a row with too many or too few values, or
    a value that is not a finite number. The values are kept as float64 as they are read (8 bytes
    each, not a Python list per row: a million points take 24 MB for three columns)."""
    from array import array

    import numpy as np

    path = regular_file(path, "points")
    _check_text(path)
    values = array("d")
    try:
        with path.open(encoding="utf-8-sig", newline="") as fh:
            _read_rows(path, csv.reader(fh), names, values)
    except UnicodeDecodeError:  # the file changed since it was checked
        raise InputError(path, "file", "is not UTF-8 text: not a CSV of points") from None
    if not values:
        raise InputError(path, "rows", "no points")
    return np.frombuffer(values, dtype=np.float64).reshape(-1, len(names)).copy()


def _check_text(path: Path, block: int = 1 << 20) -> None:
    """InputError unless the file is UTF-8 text without NUL bytes, read a block at a time."""
    import codecs

    decoder = codecs.getincrementaldecoder("utf-8")()
    offset = 0
    with path.open("rb") as fh:
        while True:
            data = fh.read(block)
            nul = data.find(bytes(1))
            if nul >= 0:
                raise InputError(path, "file", f"is binary (a NUL byte at offset {offset + nul}), not a CSV of points")
            pending = len(decoder.getstate()[0])  # bytes of a character the last block cut
            try:
                decoder.decode(data, final=not data)
            except UnicodeDecodeError as exc:
                at = offset - pending + exc.start
                raise InputError(path, "file", f"is not UTF-8 text (byte {at}): not a CSV of points") from None
            if not data:
                return
            offset += len(data)


def _read_rows(path: Path, reader, names: list[str], values) -> None:
    """The rows of the points CSV ``reader`` appended to ``values`` (names' order)."""
    try:
        header = [h.strip() for h in next(reader, [])]
        dup = sorted({h for h in header if header.count(h) > 1})
        if dup:
            raise InputError(path, "header", f"column(s) {', '.join(dup)} given more than once")
        missing = [n for n in names if n not in header]
        if missing:
            raise InputError(path, "header", f"lacks column(s) {', '.join(missing)} (need {','.join(names)})")
        extra = [h for h in header if h not in names]
        if extra:
            raise InputError(path, "header", f"unknown column(s) {', '.join(extra)} (need {','.join(names)})")
        col = [header.index(n) for n in names]
        for row in reader:
            i = reader.line_num
            if not row or all(not v.strip() for v in row):
                continue
            if len(row) != len(header):
                raise InputError(path, f"line {i}", f"has {len(row)} value(s), the header has {len(header)} columns")
            for n, k in zip(names, col):
                try:
                    v = float(row[k])
                except ValueError:
                    raise InputError(path, f"line {i}", f"{n}: {row[k]!r} is not a number") from None
                if not math.isfinite(v):
                    raise InputError(path, f"line {i}", f"{n}: {row[k]!r} is not finite")
                values.append(v)
    except csv.Error as exc:
        raise InputError(path, f"line {reader.line_num}", f"not valid CSV ({exc})") from None


def json_safe(x):
    """x with every non-finite float as None: the output is strict JSON (no NaN, no Infinity)."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_results(out: Path, files: dict) -> None:
    """{name: text or bytes} written as the folder ``out``, atomically (regsym.fsutil)."""
    from ..fsutil import write_tree_atomically

    write_tree_atomically(out, {k: (v if isinstance(v, bytes) else v.encode()) for k, v in files.items()})


def one_thread():
    """Simulation batches are small: one thread is steadier on a shared machine (docs/budgets.md)."""
    import torch

    torch.set_num_threads(1)


def add_pinn_options(parser, estimator: bool = False) -> None:
    """The flags that choose what a PINN Solution gives: ``--output`` (and ``--estimator``)."""
    from ..solution.pinn.solution import OUTPUTS

    parser.add_argument(
        "--output",
        choices=OUTPUTS,
        default=None,
        help="a PINN's steady state: refined (the default: the network refined by Newton on each point's "
        "orbit where the orbit check is trusted, a few ms an orbit; docs/pinn.md) or network (the "
        "network alone, as an exported controller computes it)",
    )
    if estimator:
        parser.add_argument(
            "--estimator",
            choices=("orbit", "map"),
            default="orbit",
            help="a PINN's error estimate: measured on each point's orbit (orbit, the default; a few ms an "
            "orbit) or read off its error map (map: microseconds, blind between the map's nodes; "
            "the network's values then)",
        )


def apply_pinn_options(sol, args) -> None:
    """Set ``--output`` (and ``--estimator``) on a PINN Solution; refuse them, given, for another
    kind, and a refined output without the orbit check that refines it (InputError)."""
    from ..solution.pinn.solution import PINNSolution, choose_output

    estimator = getattr(args, "estimator", "orbit")
    if not isinstance(sol, PINNSolution) and estimator != "orbit":
        raise InputError("--estimator", estimator, f"a PINN's choice; {args.dir} is a {sol.kind} Solution")
    if isinstance(sol, PINNSolution):
        sol.estimator = estimator  # first: whether the check refines (choose_output) depends on it
    choose_output(sol, args.output, "--output", args.dir)
