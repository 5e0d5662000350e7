"""Bad input never gets a traceback or touches the disk (issue 12, items 2, 6, 8 and 9).

Each refusal case runs the CLI (``regsym.cli.main.main`` in this process, or a
subprocess where a real signal is sent) and checks: the exit status, that the
one-line message names the item, that no traceback is printed, and that every
watched folder (the case's scratch folder, the Solution it reads, the shipped
``models/`` and ``generated/``) is byte for byte as it was: user files kept, no
partial output, no staging folder left behind.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import regsym.cli.main as cli
from regsym.errors import InputError
from regsym.fsutil import MARKER, read_marker, write_tree_atomically

REPO = Path(__file__).resolve().parent.parent
SHIPPED = [REPO / "models", REPO / "generated"]


def tree(root: Path) -> dict:
    """Every entry under ``root`` (hidden ones too): file -> sha256, folder -> 'dir', link -> target."""
    root = Path(root)
    if not os.path.lexists(root):
        return {}
    if root.is_file():
        return {".": hashlib.sha256(root.read_bytes()).hexdigest()}
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            rel = p.relative_to(root).as_posix()
            if p.is_symlink():
                out[rel] = "->" + os.readlink(p)
            elif p.is_dir():
                out[rel] = "dir"
            else:
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def run(args, capsys):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def refused(args, capsys, *, code=2, needle, watch=()):
    """Run the CLI; assert it refuses with ``code``, one line naming ``needle``, and no change on disk."""
    watch = list(watch) + SHIPPED
    before = {str(w): tree(w) for w in watch}
    rc, out, err = run(args, capsys)
    assert rc == code, (rc, err)
    assert needle in err, err
    assert "Traceback" not in out + err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for w in watch:
        assert tree(w) == before[str(w)], f"{w} changed"
    return err


@pytest.fixture(scope="module")
def sol(tmp_path_factory):
    """A small Taylor Solution of the pendulum (order 2, under a second)."""
    from regsym.solution.baseline.taylor import solve_taylor
    from regsym.symbolic.generated import load_generated

    folder = tmp_path_factory.mktemp("sol") / "taylor"
    solve_taylor(load_generated("pendulum"), order=2, mu={"Omega": 0.75}).save(folder)
    return folder


# --- item 2: --out never deletes what regsym did not write ------------------------------------------


def _user_dir(d):
    d.mkdir()
    (d / "notes.txt").write_text("my notes\n")


def _models_like(d):
    shutil.copytree(REPO / "models", d)


def _regsym_plus_user(d, sol):
    shutil.copytree(sol, d)
    (d / "notes.txt").write_text("added by the user\n")


def _regular_file(d):
    d.write_text("not a folder\n")


def _symlink(d):
    real = d.parent / "real"
    _user_dir(real)
    d.symlink_to(real)


def _bad_marker(d):
    d.mkdir()
    (d / MARKER).write_text("{ not json")
    (d / "solution.json").write_text("{}")


def _legacy_with_user_file(d, sol):
    shutil.copytree(sol, d)
    (d / MARKER).unlink()
    (d / "plot.png").write_bytes(b"\x89PNG")


PREP = {
    "user_dir": _user_dir,
    "models_like": _models_like,
    "regsym_plus_user": _regsym_plus_user,
    "file": _regular_file,
    "symlink": _symlink,
    "bad_marker": _bad_marker,
    "legacy_with_user_file": _legacy_with_user_file,
}

BASELINE = ["baseline", "pendulum", "--method", "orbit", "--radius", "1", "--set", "Omega=0.75"]
SIMULATE = ["simulate", "{sol}", "--set", "Omega=0.75", "--T", "1"]


@pytest.mark.parametrize(
    "cmd, prep, needle",
    [
        (BASELINE, "user_dir", "is not empty and not a regsym output"),
        (BASELINE, "models_like", "is not empty and not a regsym output"),
        (BASELINE, "regsym_plus_user", "holds files regsym did not write (notes.txt)"),
        (BASELINE, "file", "is a file, not a folder"),
        (BASELINE, "symlink", "is a symbolic link"),
        (BASELINE, "bad_marker", "is not empty and not a regsym output"),
        (SIMULATE, "user_dir", "not a regsym output"),
        (SIMULATE, "legacy_with_user_file", "not a regsym output"),
        (["grid", "{sol}"], "user_dir", "not a regsym output"),
        (["export", "{sol}", "--format", "c"], "user_dir", "not a regsym output"),
        (["train", "pendulum"], "user_dir", "not a regsym output"),
    ],
    ids=lambda v: v if isinstance(v, str) else v[0],
)
def test_out_folder_not_written_by_regsym_is_refused(cmd, prep, needle, sol, tmp_path, capsys):
    d = tmp_path / "out"
    fn = PREP[prep]
    fn(d, sol) if fn.__code__.co_argcount == 2 else fn(d)
    args = [a.replace("{sol}", str(sol)) for a in cmd] + ["--out", d]
    err = refused(args, capsys, needle=needle, watch=[tmp_path, sol])
    assert "--out" in err and "--force" in err and str(d) in err


@pytest.mark.parametrize(
    "cmd", [SIMULATE, ["grid", "{sol}"], ["export", "{sol}", "--format", "casadi"]], ids=lambda v: v[0]
)
def test_out_naming_a_solution_folder_is_refused(cmd, sol, capsys):
    args = [a.replace("{sol}", str(sol)) for a in cmd] + ["--out", sol]
    refused(args, capsys, needle="holds regsym solution output", watch=[sol])


@pytest.mark.parametrize(
    "where, needle",
    [
        ("under_file", "is a file, not a folder"),
        ("proc", "cannot be"),
        ("cwd", "is the current folder"),
        ("parent_of_cwd", "is the current folder or contains it"),
    ],
)
def test_out_in_a_place_that_cannot_be_written(where, needle, tmp_path, capsys, monkeypatch):
    (tmp_path / "afile").write_text("x\n")
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    out = {
        "under_file": tmp_path / "afile" / "sub",
        "proc": Path("/proc/regsym-test/out"),
        "cwd": Path("."),
        "parent_of_cwd": tmp_path,
    }[where]
    refused(BASELINE + ["--out", out], capsys, needle=needle, watch=[tmp_path])


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write anywhere")
def test_out_in_a_read_only_folder(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        refused(BASELINE + ["--out", ro / "x"], capsys, needle="no permission", watch=[tmp_path])
    finally:
        ro.chmod(0o755)


def test_own_output_is_replaced_without_force_and_force_moves_user_files_aside(tmp_path, capsys):
    d = tmp_path / "out"
    rc, _, err = run(BASELINE + ["--out", d], capsys)
    assert rc == 0, err
    first = tree(d)
    assert read_marker(d)["kind"] == "solution"
    rc, _, err = run(BASELINE[:5] + ["3"] + BASELINE[6:] + ["--out", d], capsys)  # regsym's own: replaced
    assert rc == 0 and err == "", err
    assert tree(d) != first and sorted(tree(d)) == sorted(first)
    u = tmp_path / "mine"
    _user_dir(u)
    rc, _, err = run(BASELINE + ["--out", u, "--force"], capsys)
    assert rc == 0, err
    assert "moved it to" in err and "Traceback" not in err
    assert (tmp_path / "mine.old-1" / "notes.txt").read_text() == "my notes\n"
    assert read_marker(u)["kind"] == "solution"


def test_fsutil_rules(tmp_path):
    t = tmp_path / "t"
    # a folder written before the marker existed, holding only the names regsym writes: replaced
    t.mkdir()
    (t / "a.json").write_text("old")
    write_tree_atomically(t, {"a.json": b"new", "b.csv": b"1"})
    assert (t / "a.json").read_bytes() == b"new" and read_marker(t)["files"] == ["a.json", "b.csv"]
    # a regsym output inside a regsym output (a grid's report/) is regsym's: replacing the outer one is allowed
    write_tree_atomically(t / "report", {"report.md": b"# r"}, kind="report")
    write_tree_atomically(t, {"a.json": b"newer"})
    assert not (t / "report").exists() and (t / "a.json").read_bytes() == b"newer"
    # a grid folder and its report/ from before the marker existed: replaced by a new grid
    g = tmp_path / "g"
    (g / "report").mkdir(parents=True)
    for rel in ("cells.json", "summary.json", "report/grid.png", "report/report.md"):
        (g / rel).write_text("old")
    write_tree_atomically(g, {"cells.json": b"[]", "summary.json": b"{}"})
    assert read_marker(g)["kind"] == "grid" and not (g / "report").exists()
    # ... but not when the user keeps something else in report/
    (g / "report").mkdir()
    (g / "report" / "notes.txt").write_text("mine")
    (g / MARKER).unlink()
    with pytest.raises(InputError, match="not a regsym output"):
        write_tree_atomically(g, {"cells.json": b"[]", "summary.json": b"{}"})
    # ... and a folder of the user's regsym runs is not itself regsym's
    runs = tmp_path / "runs"
    write_tree_atomically(runs / "run1", {"solution.json": b"{}"})
    with pytest.raises(InputError, match="not a regsym output"):
        write_tree_atomically(runs, {"solution.json": b"{}"})
    assert (runs / "run1" / "solution.json").is_file()
    # the marker is regsym's own
    with pytest.raises(ValueError):
        write_tree_atomically(tmp_path / "m", {MARKER: b"{}"})


def test_interrupted_write_leaves_the_old_folder(tmp_path, monkeypatch):
    t = tmp_path / "t"
    write_tree_atomically(t, {"a": b"1", "b": b"2"})
    before = tree(tmp_path)
    real = Path.write_bytes
    calls = []

    def interrupted(self, data):
        calls.append(self)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_tree_atomically(t, {"a": b"3", "b": b"4"})
    monkeypatch.undo()
    assert tree(tmp_path) == before


# --- item 6: CLI values --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, needle",
    [
        (["baseline", "pendulum", "--method", "taylor", "--radius", "inf", "--set", "Omega=0.75"], "--radius"),
        (["baseline", "pendulum", "--method", "orbit", "--radius", "nan", "--set", "Omega=0.75"], "--radius"),
        (["baseline", "pendulum", "--method", "disc", "--radius=-inf", "--set", "Omega=0.75"], "--radius"),
        (["baseline", "pendulum", "--method", "orbit", "--radius", "1e9", "--set", "Omega=0.75"], "too large"),
        (["baseline", "pendulum", "--method", "disc", "--radius", "501", "--set", "Omega=0.75"], "too large"),
        (
            ["baseline", "pendulum", "--method", "taylor", "--order", "100000", "--set", "Omega=0.75"],
            "above the limit 40",
        ),
        (["baseline", "pendulum", "--method", "taylor", "--order", "41", "--set", "Omega=0.75"], "above the limit 40"),
        (["baseline", "pendulum", "--method", "taylor", "--set", "Omega=inf"], "Omega: value 'inf' is not finite"),
        (["baseline", "pendulum", "--method", "orbit", "--radius", "1", "--set", "Omega=nan"], "Omega: value 'nan'"),
        (["trim", "pendulum", "--set", "Omega=nan"], "Omega: value 'nan' is not finite"),
        (SIMULATE[:4] + ["--T", "inf"], "--T/--dt"),
        (SIMULATE[:4] + ["--T", "nan"], "--T/--dt"),
        (SIMULATE + ["--dt", "inf"], "--T/--dt"),
        (SIMULATE[:4] + ["--T", "1e9"], "between 1 and"),
        (SIMULATE + ["--dt", "10"], "between 1 and"),
        (SIMULATE + ["--lqr-r", "-1"], "--lqr-r"),
        (SIMULATE + ["--lqr-r", "nan"], "--lqr-r"),
        (SIMULATE + ["--lqr-q", "inf"], "--lqr-q"),
        (SIMULATE + ["--set", "w1=inf"], "w1: value 'inf'"),
    ],
    ids=lambda v: " ".join(v[-3:]) if isinstance(v, list) else None,
)
def test_bad_cli_value_is_one_line_exit_2(args, needle, sol, tmp_path, capsys):
    out = ["--out", tmp_path / "out"] if args[0] in ("baseline", "simulate") else []
    args = [a.replace("{sol}", str(sol)) for a in args] + out
    refused(args, capsys, needle=needle, watch=[tmp_path, sol])
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "args", [["trim", "pendulum", "--set", "Omega=5"], BASELINE[:7] + ["Omega=0.1"]], ids=["trim", "baseline"]
)
def test_exo_parameter_outside_declared_range_warns(args, tmp_path, capsys):
    out = ["--out", tmp_path / "out"] if args[0] == "baseline" else []
    rc, _, err = run(args + out, capsys)
    assert rc == 0, err
    assert err.count("regsym: warning:") == 1 and "outside the range [0.25, 1.5]" in err, err
    assert "Omega" in err and "Traceback" not in err


# --- item 8: model files -------------------------------------------------------------------------

GOOD = """
import sympy as sp
x1, x2 = sp.symbols("x1 x2")
u1 = sp.Symbol("u1")
w1, w2 = sp.symbols("w1 w2")
Omega = sp.Symbol("Omega")
a = sp.Symbol("a")
states = [x1, x2]
inputs = [u1]
exo_states = [w1, w2]
exo_params = {Omega: (0.5, 1.0)}
params = {a: 2.0}
f = [x2, -a * x1 + u1]
h = [x1 - w1]
s = [Omega * w2, -Omega * w1]
"""


@pytest.mark.parametrize(
    "edit, code, needle",
    [
        ("params = [a]", 2, "params: must be a dict"),
        ("exo_params = [Omega]", 2, "exo_params: must be a dict"),
        ("input_bounds = [(0, 1)]", 2, "input_bounds: must be a dict"),
        ("params = {a: float('nan')}", 2, "params[a]: value nan is not finite"),
        ("params = {a: sp.nan}", 2, "params[a]: value nan is not finite"),
        ("params = {a: float('inf')}", 2, "params[a]: value inf is not finite"),
        ("params = {a: -sp.oo}", 2, "params[a]: value -oo is not finite"),
        ("exo_params = {Omega: (0.5, float('inf'))}", 2, "exo_params[Omega]: range (0.5, inf) is not finite"),
        ("exo_params = {Omega: (float('nan'), 1.0)}", 2, "exo_params[Omega]"),
        ("exo_radius = float('nan')", 2, "exo_radius: must be a finite positive number"),
        ("exo_radius = float('inf')", 2, "exo_radius: must be a finite positive number"),
        ("input_bounds = {u1: (0.0, float('inf'))}", 2, "input_bounds[u1]: (0.0, inf) is not finite"),
        ("import sys\nsys.exit(0)", 2, "file: called sys.exit(0) while being imported"),
        ("import sys\nsys.exit('bye')", 2, "file: called sys.exit('bye')"),
        ("raise RuntimeError('broken model')", 2, "file: raised RuntimeError: broken model"),
        ("raise KeyboardInterrupt", 130, "interrupted while importing the model file"),
    ],
)
def test_bad_model_file_is_refused_by_derive(edit, code, needle, tmp_path, capsys):
    path = tmp_path / "badtoy.py"
    path.write_text(textwrap.dedent(GOOD) + "\n" + edit + "\n")
    err = refused(["derive", path], capsys, code=code, needle=needle, watch=[tmp_path])
    assert str(path) in err
    assert not (REPO / "generated" / "badtoy").exists()


def test_derive_of_another_file_with_a_shipped_name_is_refused(tmp_path, capsys):
    other = tmp_path / "pendulum.py"
    shutil.copy(REPO / "models" / "pendulum.py", other)
    err = refused(["derive", other], capsys, needle="another model file of the same name", watch=[tmp_path])
    assert str(other) in err and "--force" in err


def test_write_generated_with_force_replaces_a_folder_from_another_source(tmp_path, derived):
    from regsym.errors import ModelError
    from regsym.symbolic.codegen import write_generated
    from regsym.symbolic.derive import derive
    from regsym.symbolic.model import load_model

    root = tmp_path / "gen"
    write_generated(derived("pendulum"), root=root)
    other = tmp_path / "elsewhere" / "pendulum.py"
    other.parent.mkdir()
    shutil.copy(REPO / "models" / "pendulum.py", other)
    eqs = derive(load_model(other))
    with pytest.raises(ModelError, match="same name"):
        write_generated(eqs, root=root)
    assert read_marker(root / "pendulum")["source"] == "models/pendulum.py"
    write_generated(eqs, root=root, force=True)
    assert read_marker(root / "pendulum")["source"] == str(other.resolve())
    write_generated(eqs, root=root)  # the same file again: no --force needed


def test_shipped_generated_folders_carry_their_marker():
    for folder in sorted((REPO / "generated").iterdir()):
        m = read_marker(folder)
        assert m is not None and m["kind"] == "generated" and m["source"] == f"models/{folder.name}.py", folder


# --- item 9: interrupts and the report ---------------------------------------------------------------


def _fake_grid(folder: Path, sol: Path):
    import json

    folder.mkdir()
    cells = [{"w1": 1.0, "Omega": 0.75, "mean_abs_ez": 1e-3, "training": False, "diverged": False}]
    summary = {
        "cells": 1,
        "feasible": 1,
        "median": 1e-3,
        "mean": 1e-3,
        "max": 1e-3,
        "share_diverged": 0.0,
        "share_infeasible": 0.0,
        "lqr": {"q": 1.0, "r": 10.0},
    }
    config = {"grid": {"sim": {"T": 1.0, "dt": 0.01}}, "solution": str(sol), "reference": None}
    for name, data in (("cells.json", cells), ("summary.json", summary), ("config.json", config)):
        (folder / name).write_text(json.dumps(data))


def test_interrupted_report_keeps_the_previous_report(sol, tmp_path, capsys, monkeypatch):
    import regsym.closed_loop.plots as plots

    grid = tmp_path / "grid"
    _fake_grid(grid, sol)
    write_tree_atomically(grid / "report", {"report.md": b"# the previous report\n", "grid.png": b"png"}, kind="report")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "histogram", interrupted)  # after grid.png is drawn
    refused(["report", grid], capsys, code=130, needle="regsym: interrupted", watch=[tmp_path, sol])


def test_report_into_a_user_folder_is_refused(sol, tmp_path, capsys):
    grid = tmp_path / "grid"
    _fake_grid(grid, sol)
    _user_dir(grid / "report")
    refused(["report", grid], capsys, needle="not a regsym output", watch=[tmp_path, sol])


def test_ctrl_c_in_a_command_is_exit_130_without_traceback(tmp_path, capsys, monkeypatch):
    def slow(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_trim", slow)
    refused(["trim", "pendulum"], capsys, code=130, needle="regsym: interrupted", watch=[tmp_path])


def test_ctrl_c_while_a_class_is_created_is_exit_130_too(tmp_path, capsys, monkeypatch):
    """Ctrl-C inside a class body (torch's, at import): Python wraps the KeyboardInterrupt in a
    RuntimeError ("Error calling __set_name__ ..."); still one line and 130. Another
    RuntimeError stays an error."""

    def wrapped(args):  # what Python 3.11 raises for a KeyboardInterrupt inside __set_name__
        raise RuntimeError("Error calling __set_name__ on 'Slow' instance 'attr' in 'Owner'") from KeyboardInterrupt()

    monkeypatch.setattr(cli, "cmd_trim", wrapped)
    refused(["trim", "pendulum"], capsys, code=130, needle="regsym: interrupted", watch=[tmp_path])

    def other(args):
        raise RuntimeError("not an interrupt")

    monkeypatch.setattr(cli, "cmd_trim", other)
    with pytest.raises(RuntimeError, match="not an interrupt"):
        cli.main(["trim", "pendulum"])

    def after_a_caught_interrupt(args):  # an earlier Ctrl-C handled, its context suppressed: an error
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise RuntimeError("a real failure") from None

    monkeypatch.setattr(cli, "cmd_trim", after_a_caught_interrupt)
    with pytest.raises(RuntimeError, match="a real failure"):
        cli.main(["trim", "pendulum"])


@pytest.mark.parametrize("delay", [1.0, 3.0], ids=["start-up", "solving"])
def test_sigint_during_a_run(delay, tmp_path):
    """A real Ctrl-C (SIGINT) while importing or solving: exit 130, one line, no traceback, no output."""
    out = tmp_path / "out"
    before = tree(tmp_path)
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "regsym",
            "baseline",
            "pendulum",
            "--method",
            "taylor",
            "--order",
            "30",
            "--set",
            "Omega=0.75",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        # a background job inherits SIGINT ignored, and Python then keeps it ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    # 130 from regsym; once in a few runs on a loaded machine the interpreter instead ends by SIGINT
    # after regsym's message (cause not found; a shell shows 130 for both)
    assert p.returncode in (130, -signal.SIGINT), err
    assert "interrupted" in err and "Traceback" not in err, err
    assert tree(tmp_path) == before


# --- item 7: points files -----------------------------------------------------------------------------

POINTS = {
    "binary": (b"w1,w2,Omega\n\x00\x01\x02\x7fELF\n", "file: is binary"),
    "not_utf8": (b"w1,w2,Omega\n\xff\xfe,0,0.75\n", "file: is not UTF-8 text"),
    "extra_value": (b"w1,w2,Omega\n1,0,0.75,9\n", "line 2: has 4 value(s), the header has 3 columns"),
    "missing_value": (b"w1,w2,Omega\n1,0.75\n", "line 2: has 2 value(s), the header has 3 columns"),
    "duplicated_column": (b"w1,w2,Omega,w1\n1,0,0.75,2\n", "header: column(s) w1 given more than once"),
    "nan": (b"w1,w2,Omega\n1,0,0.75\nnan,0,0.75\n", "line 3: w1: 'nan' is not finite"),
    "inf": (b"w1,w2,Omega\n1,inf,0.75\n", "line 2: w2: 'inf' is not finite"),
    "minus_infinity": (b"w1,w2,Omega\n1,0,-Infinity\n", "line 2: Omega: '-Infinity' is not finite"),
    "not_a_number": (b"w1,w2,Omega\n1,zero,0.75\n", "line 2: w2: 'zero' is not a number"),
    "unknown_column": (b"w1,w2,Omega,t\n1,0,0.75,0\n", "header: unknown column(s) t"),
    "no_rows": (b"w1,w2,Omega\n\n", "rows: no points"),
}


@pytest.mark.parametrize("case", sorted(POINTS))
def test_bad_points_file_is_one_line_exit_2(case, sol, tmp_path, capsys):
    data, needle = POINTS[case]
    pts = tmp_path / "pts.csv"
    pts.write_bytes(data)
    err = refused(["eval", sol, "--points", pts, "--json"], capsys, needle=needle, watch=[tmp_path, sol])
    assert str(pts) in err


def test_eval_output_is_strict_json(orbit_sol, tmp_path, capsys):
    """Valid, out-of-region and reordered-column points: the output parses as strict JSON."""
    import json

    pts = tmp_path / "pts.csv"
    pts.write_text("Omega,w2,w1\n0.75,0,1\n0.75,0,40\n1.0,0,1\n")
    rc, out, err = run(["eval", orbit_sol, "--points", pts, "--json"], capsys)
    assert rc == 0, err

    def no_constants(name):
        raise AssertionError(f"{name} in the output")

    got = json.loads(out, parse_constant=no_constants)
    assert [p["valid"] for p in got["points"]] == [True, False, False]
    assert got["points"][0]["w1"] == 1.0 and got["points"][1]["theta"] is None


# --- item 5 (and 4): training and grid configs ---------------------------------------------------------

TRAIN_CONFIGS = [
    ("[optim]\nlr_init = inf", "optim.lr_init: must be a finite number > 0"),
    ("[optim]\nlr_init = nan", "optim.lr_init: must be a finite number > 0"),
    ('[optim]\nlr_init = "fast"', "optim.lr_init: must be a finite number > 0, got 'fast'"),
    ("[optim]\nlr_init = 1e-3\nlr_final = 1e-2", "optim.lr_final: need 0 < lr_final <= lr_init"),
    ("[optim]\nlr_final = -inf", "optim.lr_final: must be a finite number > 0"),
    ('[network]\nmu_input = "sqrt"', "network.mu_input: 'sqrt' is not one of auto, log, linear"),
    ("[optim]\nepochs = 2.5", "optim.epochs: must be a positive integer"),
    ('[sampling]\nn_samples = "many"', "sampling.n_samples: must be an integer between 1 and"),
    ("[sampling]\nn_samples = 1e12", "sampling.n_samples"),
    ("[sampling]\nradius_step = 0", "sampling.radius_step: must be a finite number > 0"),
    ("[sampling]\nradius = -1", "sampling.radius: must be a finite number > 0"),
    ("[sampling]\nradius = inf", "sampling.radius"),
    ("[sampling]\nmargin = nan", "sampling.margin"),
    ('[sampling]\nresample = "no"', "sampling.resample: must be true or false"),
    ('[sampling]\nmu_values = "x"', "sampling.mu_values: must be a non-empty list"),
    ("[sampling]\nmu_values = [[0.5], [nan]]", "sampling.mu_values: must be a non-empty list of finite"),
    ("[sampling]\nmu_values = [[0.5], [5.0]]", "sampling.mu_values: Omega = 5 is outside the range [0.25, 1.5]"),
    ("[sampling]\nmu_values = [0.1]", "sampling.mu_values: Omega = 0.1 is outside the range"),
    ("[sampling]\nmu_values = [[0.5, 1.0]]", "has 2 value(s); pendulum has 1 exosystem parameter(s)"),
    ('[loss]\nlambda_bc = "x"', "loss.lambda_bc: must be a finite number >= 0, got 'x'"),
    ("[loss]\nlambda_bc = inf", "loss.lambda_bc"),
    ("[loss]\nrow_weights = [1.0, inf, 1.0]", "loss.row_weights: must be a list of positive finite numbers"),
    ('[network]\nlinear_skip = "yes"', "network.linear_skip: must be true or false, got 'yes'"),
    ("[network]\nhidden = [8, 0]", "network.hidden: must be a list of positive layer widths"),
    ("[optim]\nstages = 2", "optim.stages"),
    ("[validation]\ntol = inf", "validation.tol: must be a finite number > 0"),
    ("[validation]\nmin_share = 2", "validation.min_share: must be a number in (0, 1]"),
]


@pytest.mark.parametrize("body, needle", TRAIN_CONFIGS, ids=[b.replace("\n", " ") for b, _ in TRAIN_CONFIGS])
def test_bad_training_config_is_refused_before_training(body, needle, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(body + "\n")
    err = refused(
        ["train", "pendulum", "--config", cfg, "--out", tmp_path / "out"], capsys, needle=needle, watch=[tmp_path]
    )
    assert str(cfg) in err


GRID_CONFIGS = [
    ("[w1]\nstep = 0", "w1.step: must be positive"),
    ("[Omega]\nstep = -0.1", "Omega.step: must be positive"),
    ("[w1]\nstart = 2.0\nstop = 1.0", "w1.stop: 1.0 is below start 2.0: the axis is empty"),
    ('[w1]\nstop = "six"', "w1.stop: must be a finite number"),
    ("[Omega]\nstart = nan", "Omega.start: must be a finite number"),
    ("[w1]\nstep = 1e-9", "w1.step: gives"),
    ('[sim]\ndt = "fast"', "sim.dt: must be a finite positive number, got 'fast'"),
    ("[sim]\nT = inf", "sim.T: must be a finite positive number"),
    ("[sim]\nT = 1e9", "between 1 and 1e+06"),
    ("[sim]\nstate_bound = 0", "sim.state_bound"),
    ("[lqr]\nr = -1", "lqr.r: must be a positive finite number"),
    ('[stabilizer]\nkind = "pid"', "stabilizer.kind: 'pid' is not one of"),
]


@pytest.mark.parametrize("body, needle", GRID_CONFIGS, ids=[b.replace("\n", " ") for b, _ in GRID_CONFIGS])
def test_bad_grid_config_is_refused(body, needle, sol, tmp_path, capsys):
    cfg = tmp_path / "g.toml"
    cfg.write_text(body + "\n")
    err = refused(
        ["grid", sol, "--config", cfg, "--out", tmp_path / "out"], capsys, needle=needle, watch=[tmp_path, sol]
    )
    assert str(cfg) in err


# --- items 3 and 4: a Solution's arrays against the model and its own metadata -----------------------


def _resign(folder: Path) -> None:
    """Record the folder's current files in solution.json's digests, as regsym's own save would: the
    array checks must hold even where the digests agree (a writer's bug, not a damaged file)."""
    import json

    from regsym.solution.protocol import _meta_digest, _sha256

    meta = json.loads((folder / "solution.json").read_text())
    files = {n: _sha256((folder / n).read_bytes()) for n in meta["integrity"]["files"] if (folder / n).is_file()}
    meta["integrity"] = {"files": files, "metadata": _meta_digest(meta)}
    (folder / "solution.json").write_text(json.dumps(meta))


def _edit_arrays(folder: Path, fn, *, resign=True) -> None:
    import numpy as np

    with np.load(folder / "arrays.npz") as d:
        arrays = {k: d[k] for k in d.files}
    fn(arrays)
    np.savez(folder / "arrays.npz", **arrays)
    if resign:
        _resign(folder)


def _edit_meta(folder: Path, fn, *, resign=True) -> None:
    import json

    meta = json.loads((folder / "solution.json").read_text())
    fn(meta)
    (folder / "solution.json").write_text(json.dumps(meta))
    if resign:
        _resign(folder)


def _drop_digests(folder: Path) -> None:
    _edit_meta(folder, lambda m: m.pop("integrity"), resign=False)


@pytest.fixture(scope="module")
def heli_taylor(tmp_path_factory):
    """The helicopter's Taylor Solution at the same Omega, radius and order as ``sol``: same shapes."""
    from regsym.solution.baseline.taylor import solve_taylor
    from regsym.symbolic.generated import load_generated

    folder = tmp_path_factory.mktemp("heli") / "taylor"
    solve_taylor(load_generated("helicopter"), order=2, mu={"Omega": 0.75}, radius=1.5).save(folder)
    return folder


@pytest.fixture(scope="module")
def orbit_sol(tmp_path_factory):
    from regsym.solution.baseline.orbit import solve_orbit
    from regsym.symbolic.generated import load_generated

    folder = tmp_path_factory.mktemp("orbit") / "orbit"
    solve_orbit(load_generated("pendulum"), radius=1.0, mu={"Omega": 0.75}).save(folder)
    return folder


TINY = (
    '[network]\nhidden = [4]\n[sampling]\nkind = "polar"\nn_samples = 60\n'
    "[optim]\nepochs = 1\nlm_iterations = 0\n[validation]\nenabled = false\n"
)


@pytest.fixture(scope="module")
def tiny_pinn(tmp_path_factory):
    """A PINN of the pendulum trained for one epoch on 60 points (about a second), with checkpoint."""
    from seeded import seeded_train

    from regsym.solution.pinn.config import load_config
    from regsym.symbolic.generated import load_generated

    root = tmp_path_factory.mktemp("pinn")
    (root / "tiny.toml").write_text(TINY)
    folder = root / "pinn"
    seeded_train(load_generated("pendulum"), load_config(root / "tiny.toml"), out=folder)
    return folder


def _swap_from(other):
    def prep(d, fixtures):
        shutil.copy(fixtures[other] / "arrays.npz", d / "arrays.npz")

    return prep


def _set(name, fn):
    return lambda d, fx: _edit_arrays(d, lambda a: a.__setitem__(name, fn(a[name])))


def _del(name):
    return lambda d, fx: _edit_arrays(d, lambda a: a.pop(name))


def _undigested(edit):
    """Remove solution.json's digests after an edit of the arrays (what deleting one key of the
    JSON did: the folder was then checked as one from before the digests, and the edit passed)."""

    def prep(d, fixtures):
        _edit_arrays(d, edit, resign=False)
        _drop_digests(d)

    return prep


def _scaled(prefix):
    def edit(a):
        for k in [k for k in a if k.startswith(prefix)]:
            a[k] = a[k] * 1.5

    return edit


def _nan_at(a, idx=(0,)):
    import numpy as np

    a = np.array(a, dtype=float)
    a.flat[idx[0]] = np.nan
    return a


ARRAY_CASES = {
    # (Solution, preparation, message)
    "heli_arrays_in_pendulum": ("sol", _swap_from("heli"), "do not match solution.json (sha256 differs)"),
    "orbit_arrays_in_taylor": ("sol", _swap_from("orbit"), "copied from another Solution"),
    "taylor_scaled_no_digests": ("sol", _undigested(_scaled("sig_")), "integrity: missing: solution.json records no"),
    "pinn_scaled_no_digests": ("pinn", _undigested(_scaled("net.")), "integrity: missing: solution.json records no"),
    "orbit_no_digests": ("orbit", _undigested(lambda a: None), "integrity: missing"),
    "missing_array": ("sol", _del("sig_2"), "lacks array 'sig_2' (order 2)"),
    "missing_required": ("orbit", _del("omega"), "lacks array 'omega'"),
    "wrong_shape": ("sol", _set("sig_1", lambda a: a[:2]), "sig_1: shape (2, 2) does not fit pendulum"),
    "orbit_wrong_rows": ("orbit", _set("nodes", lambda a: a[:2]), "nodes: shape (2, 65) does not fit pendulum"),
    "int_coefficients": ("sol", _set("sig_1", lambda a: a.astype(int)), "sig_1: dtype int64 is not a float"),
    "complex_coefficients": ("sol", _set("sig_1", lambda a: a.astype(complex)), "dtype complex128 is not a real"),
    "string_array": ("orbit", _set("mu", lambda a: a.astype(str)), "mu: dtype <U"),
    "nan_coefficient": ("sol", _set("sig_2", _nan_at), "sig_2: holds 1 non-finite value(s)"),
    "inf_omega": ("orbit", _set("omega", lambda a: a * float("inf")), "omega: holds 1 non-finite"),
    "nan_nodes": ("orbit", _set("nodes", _nan_at), "nodes: holds 1 non-finite"),
    "extra_array": (
        "sol",
        lambda d, fx: _edit_arrays(d, lambda a: a.__setitem__("sig_9", a["sig_2"])),
        "sig_9: shape (3, 3) does not fit pendulum",
    ),
    "pinn_extra_weight": (
        "pinn",
        lambda d, fx: _edit_arrays(d, lambda a: a.__setitem__("net.layers.5.weight", a["net.layers.0.weight"])),
        "net.layers.5.weight: unexpected array in a pinn Solution",
    ),
    "order_mismatch": ("sol", _set("order", lambda a: a + 5), "order: 7 does not match the Solution's config order 2"),
    "mu_mismatch": ("sol", _set("mu", lambda a: a + 0.25), "does not match the Solution's config mu"),
    "omega_mismatch": ("orbit", _set("omega", lambda a: a * 2), "is not pendulum's exosystem frequency"),
    "radius_mismatch": ("orbit", _set("radius", lambda a: a * 2), "radius: 2 does not match the Solution's config"),
    "metadata_edited": (
        "sol",
        lambda d, fx: _edit_meta(d, lambda m: m["config"].update(radius=9.0), resign=False),
        "solution.json was modified since regsym wrote it",
    ),
    "metadata_not_object": ("sol", lambda d, fx: (d / "solution.json").write_text("[1, 2]"), "must be an object"),
    "kind_not_string": (
        "sol",
        lambda d, fx: _edit_meta(d, lambda m: m.update(kind=["taylor"])),
        "kind: must be a string",
    ),
    "object_array": (
        "sol",
        lambda d, fx: _edit_arrays(
            d, lambda a: a.__setitem__("omega", __import__("numpy").array([print], dtype=object))
        ),
        "Object arrays cannot be loaded",
    ),
    # a PINN's network against the model and its config
    "pinn_nan_weight": ("pinn", _set("net.layers.0.weight", _nan_at), "net.layers.0.weight: holds 1 non-finite"),
    "pinn_inf_scale": ("pinn", _set("net.out_scale", lambda a: a * float("inf")), "net.out_scale: holds 3 non-finite"),
    "pinn_wrong_inputs": ("pinn", _set("net.layers.0.weight", lambda a: a[:, :2]), "shape (4, 2) does not fit"),
    "pinn_wrong_outputs": ("pinn", _set("net.layers.1.weight", lambda a: a[:2]), "expected (3, 4)"),
    "pinn_missing_bias": ("pinn", _del("net.layers.1.bias"), "lacks array 'net.layers.1.bias'"),
    "pinn_missing_scaling": ("pinn", _del("net.in_shift"), "lacks array 'net.in_shift'"),
    "pinn_float32": (
        "pinn",
        _set("net.layers.0.bias", lambda a: a.astype("float32")),
        "dtype float32 does not match the configured float64",
    ),
    "pinn_mu_outside_model": ("pinn", _set("mu_hi", lambda a: a * 10), "is not within pendulum's range of Omega"),
    "pinn_no_dtype": (
        "pinn",
        lambda d, fx: _edit_meta(d, lambda m: m["config"]["train"]["optim"].pop("dtype")),
        "config.train.optim.dtype",
    ),
    "pinn_diverged_mark": (
        "pinn",
        lambda d, fx: _edit_meta(d, lambda m: m["metrics"].update(diverged="loss 1e17")),
        "metrics.diverged: the training that wrote this Solution diverged",
    ),
    "checkpoint_modified": (
        "pinn",
        lambda d, fx: (d / "checkpoint.pt").write_bytes((d / "checkpoint.pt").read_bytes()[:-7]),
        "checkpoint.pt: file: modified since regsym wrote it",
    ),
}


@pytest.mark.parametrize("case", list(ARRAY_CASES))
def test_solution_arrays_not_fitting_the_model_are_refused(
    case, sol, heli_taylor, orbit_sol, tiny_pinn, tmp_path, capsys
):
    which, prep, needle = ARRAY_CASES[case]
    fixtures = {"sol": sol, "heli": heli_taylor, "orbit": orbit_sol, "pinn": tiny_pinn}
    d = tmp_path / "s"
    shutil.copytree(fixtures[which], d)
    prep(d, fixtures)
    pts = tmp_path / "pts.csv"
    pts.write_text("w1,w2,Omega\n1,0,0.75\n")
    refused(["eval", d, "--points", pts, "--json"], capsys, needle=needle, watch=[tmp_path])


def test_export_of_non_finite_weights_is_refused(tiny_pinn, tmp_path, capsys):
    import numpy as np

    from regsym.export import export_files
    from regsym.solution.loader import load_solution

    d = tmp_path / "s"
    shutil.copytree(tiny_pinn, d)
    _edit_arrays(d, lambda a: a.__setitem__("net.layers.1.bias", a["net.layers.1.bias"] * np.inf))
    args = ["export", d, "--format", "c", "--allow-invalid", "--out", tmp_path / "c"]  # tiny_pinn: no error map
    code, out, err = run([str(a) for a in args], capsys)
    assert code == 2 and "non-finite" in err and not (tmp_path / "c").exists(), err
    s = load_solution(tiny_pinn)  # the library path: a Solution whose weights went bad in memory
    s.arrays["net.layers.0.weight"] = s.arrays["net.layers.0.weight"] * np.nan
    with pytest.raises(InputError, match="net.layers.0.weight: holds 12 non-finite"):
        export_files(s, "c")


def test_save_refuses_non_finite_arrays(sol, tmp_path):
    import numpy as np

    from regsym.errors import NumericalError
    from regsym.solution.loader import load_solution

    s = load_solution(sol)
    target = tmp_path / "copy"
    shutil.copytree(sol, target)
    before = tree(tmp_path)
    s.arrays["sig_1"] = s.arrays["sig_1"] * np.nan
    with pytest.raises(NumericalError, match="not saved: .*'sig_1' holds 6 non-finite"):
        s.save(target)
    assert tree(tmp_path) == before


# --- item 9: interrupted and diverging trainings ---------------------------------------------------


def _no_tqdm(monkeypatch):
    """tqdm's bar on stderr would make the one-line check meaningless: plain progress lines instead."""
    monkeypatch.setitem(sys.modules, "tqdm", None)


def test_ctrl_c_before_the_first_epoch_says_nothing_was_saved(tmp_path, capsys, monkeypatch):
    import regsym.solution.pinn.train as tr

    _no_tqdm(monkeypatch)
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tr, "training_set", interrupted)
    err = refused(
        ["train", "pendulum", "--config", cfg, "--out", tmp_path / "out"],
        capsys,
        code=130,
        needle="interrupted before the first epoch ended: nothing was saved",
        watch=[tmp_path],
    )
    assert "last completed epoch" not in err and "--resume" not in err


def test_ctrl_c_after_an_epoch_names_the_saved_epoch(tmp_path, capsys, monkeypatch):
    import regsym.solution.pinn.train as tr

    _no_tqdm(monkeypatch)
    cfg = tmp_path / "tiny.toml"
    longer = "epochs = 2\nlm_iterations = 5\nlm_polish_iterations = 0"
    cfg.write_text(TINY.replace("epochs = 1\nlm_iterations = 0", longer))

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tr, "levenberg_marquardt", interrupted)  # after both Adam epochs
    rc, out, err = run(["train", "pendulum", "--config", cfg, "--out", tmp_path / "out"], capsys)
    assert rc == 130 and "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: the last completed epoch (2) is saved in") and "--resume" in last, err


def test_diverging_training_is_exit_3_and_its_folder_is_refused(tmp_path, capsys, monkeypatch):
    """lr_init = 1e8: the loss grows to about 1e18 (finite); exit 3, and the folder, marked, is refused."""
    _no_tqdm(monkeypatch)
    cfg = tmp_path / "div.toml"
    cfg.write_text(
        TINY.replace("n_samples = 60", "n_samples = 400").replace(
            "epochs = 1", "epochs = 5\nlr_init = 1e8\nlr_final = 1e7"
        )
    )
    out = tmp_path / "out"
    rc, _, err = run(["train", "pendulum", "--config", cfg, "--out", out], capsys)
    last = err.strip().splitlines()[-1]
    assert rc == 3 and "Traceback" not in err, err
    assert last.startswith("regsym: numerical failure: the training diverged:") and "optim.lr_init" in last, err
    pts = tmp_path / "pts.csv"
    pts.write_text("w1,w2,Omega\n1,0,0.75\n")
    refused(["eval", out, "--points", pts], capsys, needle="metrics.diverged", watch=[tmp_path])


# --- the corruption test: damaged Solution folders and checkpoints ------------------------------------


class _Opens:
    """Unpickling this creates a file: the proof that code ran on load."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _corrupt(rng, d: Path, fixtures: dict) -> str:
    """Damage one file of the Solution folder d at random; returns what was done."""
    files = sorted(p.name for p in d.iterdir() if p.is_file())
    name = rng.choice(files + ["arrays.npz", "solution.json"] * 2)  # the files eval reads, more often
    p = d / name
    data = p.read_bytes()
    op = rng.choice(["truncate", "flip", "flip", "swap"])
    if op == "truncate":
        p.write_bytes(data[: rng.randrange(len(data))])
    elif op == "flip":
        b = bytearray(data)
        for _ in range(rng.choice([1, 1, 2, 8])):
            i = rng.randrange(len(b))
            b[i] = b[i] ^ (1 << rng.randrange(8)) if rng.random() < 0.5 else rng.randrange(256)
        p.write_bytes(bytes(b))
    else:
        other = rng.choice([k for k in fixtures if (fixtures[k] / name).is_file()])
        shutil.copy(fixtures[other] / name, p)
    return f"{op} {name}"


def test_corrupted_solution_folders_never_give_a_traceback_or_a_wrong_answer(
    sol, heli_taylor, orbit_sol, tiny_pinn, tmp_path, capsys, monkeypatch
):
    """Seeded: random truncations, byte flips and swapped files (arrays.npz, solution.json, checkpoint.pt,
    the marker, ...) of Taylor, orbit and PINN folders. eval either refuses (exit 2, one line) or
    answers exactly what the intact folder answers;
    a damaged checkpoint is refused by --resume; a pickle planted in arrays.npz or checkpoint.pt never runs."""
    import random

    _no_tqdm(monkeypatch)
    fixtures = {"taylor": sol, "heli": heli_taylor, "orbit": orbit_sol, "pinn": tiny_pinn}
    pts = tmp_path / "pts.csv"
    pts.write_text("w1,w2,Omega\n1,0,0.75\n0,1,0.75\n")
    intact = {}
    for k in fixtures:
        rc, out, err = run(["eval", fixtures[k], "--points", pts, "--json"], capsys)
        assert rc == 0, (k, err)
        intact[k] = out
    rng = random.Random(20261214)
    outcomes = {"refused": 0, "same answer": 0}
    for trial in range(160):
        k = rng.choice([k for k in fixtures if k != "heli"])
        d = tmp_path / f"t{trial}"
        shutil.copytree(fixtures[k], d)
        what = _corrupt(rng, d, fixtures)
        before = tree(d)
        rc, out, err = run(["eval", d, "--points", pts, "--json"], capsys)
        assert "Traceback" not in out + err, (k, what, err)
        assert tree(d) == before, (k, what)
        if rc == 0:
            assert out == intact[k], (k, what, out)  # never a different answer from a damaged folder
            outcomes["same answer"] += 1
        else:
            assert rc == 2 and err.startswith("regsym: error: ") and len(err.strip().splitlines()) == 1, (k, what, err)
            outcomes["refused"] += 1
        shutil.rmtree(d)
    assert outcomes["refused"] > 100, outcomes

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    ran = tmp_path / "code-ran"
    import pickle

    import numpy as np

    planted = {"checkpoint.pt": pickle.dumps({"optimizer": _Opens(ran)})}
    for trial in range(10):
        d = tmp_path / f"r{trial}"
        shutil.copytree(tiny_pinn, d)
        ck = d / "checkpoint.pt"
        if trial < 6:
            b = bytearray(ck.read_bytes())
            i = rng.randrange(len(b))
            b[i] ^= 0xFF
            ck.write_bytes(bytes(b[: len(b) - rng.randrange(3) * 100]))
        elif trial < 8:
            ck.write_bytes(planted["checkpoint.pt"])
            if trial == 7:  # digests that agree: torch.load(weights_only=True) must refuse it
                _resign(d)
        else:
            with np.load(d / "arrays.npz") as a:
                arrays = {n: a[n] for n in a.files}
            arrays["radius"] = np.array([_Opens(ran)], dtype=object)
            np.savez(d / "arrays.npz", **arrays)
            if trial == 9:
                _resign(d)
        rc, out, err = run(
            ["train", "pendulum", "--config", cfg, "--resume", d, "--out", tmp_path / f"o{trial}"], capsys
        )
        last = err.strip().splitlines()[-1]  # (a solver's warning may come first)
        assert rc == 2 and "Traceback" not in err and last.startswith("regsym: error: "), (trial, err)
        assert not ran.exists(), "unpickling ran code"
        assert not (tmp_path / f"o{trial}").exists()


def test_a_pinn_without_its_error_map_has_no_valid_point(tiny_pinn, tmp_path, capsys):
    """The tiny PINN (trained without validation, so without an error map): eval answers every point
    valid: false, naming the missing map, and simulate refuses it without --allow-invalid."""
    import json

    pts = tmp_path / "pts.csv"
    pts.write_text("w1,w2,Omega\n1,0,0.75\n0,0.2,0.5\n")
    rc, out, err = run(["eval", tiny_pinn, "--points", pts, "--json"], capsys)
    assert rc == 0, err
    rows = json.loads(out)["points"] if isinstance(json.loads(out), dict) else json.loads(out)
    assert rows and all(r["valid"] is False for r in rows), rows
    assert all("no error map" in r["reason"] for r in rows), rows
    rc, out, err = run(["simulate", tiny_pinn, "--set", "Omega=0.75", "--T", "0.1", "--out", tmp_path / "s"], capsys)
    assert rc == 2 and "no error map" in err, err


def test_export_of_a_pinn_without_its_error_map_needs_allow_invalid(tiny_pinn, tmp_path, capsys):
    """The tiny PINN was trained without validation: export refuses it (its error is unknown
    everywhere) unless --allow-invalid, which exports it with one warning."""
    refused(
        ["export", tiny_pinn, "--format", "casadi", "--out", tmp_path / "e"],
        capsys,
        needle="has no error map",
        watch=[tmp_path],
    )
    code, out, err = run(
        ["export", str(tiny_pinn), "--format", "casadi", "--allow-invalid", "--out", str(tmp_path / "e")], capsys
    )
    assert code == 0 and err.startswith("regsym: warning: ") and "exported anyway" in err, err
    assert (tmp_path / "e" / "export.json").is_file()
