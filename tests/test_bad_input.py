"""Bad input never gets a traceback or touches the disk (issue 12, items 2, 6, 8 and 9).

Each refusal case runs the CLI (``regsym.cli.main`` in this process, or a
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

from regsym import cli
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
    from regsym.baseline.taylor import solve_taylor
    from regsym.generated import load_generated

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


PREP = {"user_dir": _user_dir, "models_like": _models_like, "regsym_plus_user": _regsym_plus_user,
        "file": _regular_file, "symlink": _symlink, "bad_marker": _bad_marker,
        "legacy_with_user_file": _legacy_with_user_file}

BASELINE = ["baseline", "pendulum", "--method", "taylor", "--order", "2", "--set", "Omega=0.75"]
SIMULATE = ["simulate", "{sol}", "--set", "Omega=0.75", "--T", "1"]


@pytest.mark.parametrize("cmd, prep, needle", [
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
], ids=lambda v: v if isinstance(v, str) else v[0])
def test_out_folder_not_written_by_regsym_is_refused(cmd, prep, needle, sol, tmp_path, capsys):
    d = tmp_path / "out"
    fn = PREP[prep]
    fn(d, sol) if fn.__code__.co_argcount == 2 else fn(d)
    args = [a.replace("{sol}", str(sol)) for a in cmd] + ["--out", d]
    err = refused(args, capsys, needle=needle, watch=[tmp_path, sol])
    assert "--out" in err and "--force" in err and str(d) in err


@pytest.mark.parametrize("cmd", [SIMULATE, ["grid", "{sol}"], ["export", "{sol}", "--format", "casadi"]],
                         ids=lambda v: v[0])
def test_out_naming_a_solution_folder_is_refused(cmd, sol, capsys):
    args = [a.replace("{sol}", str(sol)) for a in cmd] + ["--out", sol]
    refused(args, capsys, needle="holds regsym solution output", watch=[sol])


@pytest.mark.parametrize("where, needle", [
    ("under_file", "is a file, not a folder"),
    ("proc", "cannot be"),
    ("cwd", "is the current folder"),
    ("parent_of_cwd", "is the current folder or contains it"),
])
def test_out_in_a_place_that_cannot_be_written(where, needle, tmp_path, capsys, monkeypatch):
    (tmp_path / "afile").write_text("x\n")
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    out = {"under_file": tmp_path / "afile" / "sub", "proc": Path("/proc/regsym-test/out"),
           "cwd": Path("."), "parent_of_cwd": tmp_path}[where]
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
    rc, _, err = run(BASELINE[:5] + ["3"] + BASELINE[6:] + ["--out", d], capsys)   # regsym's own: replaced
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

@pytest.mark.parametrize("args, needle", [
    (["baseline", "pendulum", "--method", "taylor", "--radius", "inf", "--set", "Omega=0.75"], "--radius"),
    (["baseline", "pendulum", "--method", "orbit", "--radius", "nan", "--set", "Omega=0.75"], "--radius"),
    (["baseline", "pendulum", "--method", "disc", "--radius=-inf", "--set", "Omega=0.75"], "--radius"),
    (["baseline", "pendulum", "--method", "orbit", "--radius", "1e9", "--set", "Omega=0.75"], "too large"),
    (["baseline", "pendulum", "--method", "disc", "--radius", "501", "--set", "Omega=0.75"], "too large"),
    (["baseline", "pendulum", "--method", "taylor", "--order", "100000", "--set", "Omega=0.75"], "above the limit 40"),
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
], ids=lambda v: " ".join(v[-3:]) if isinstance(v, list) else None)
def test_bad_cli_value_is_one_line_exit_2(args, needle, sol, tmp_path, capsys):
    out = ["--out", tmp_path / "out"] if args[0] in ("baseline", "simulate") else []
    args = [a.replace("{sol}", str(sol)) for a in args] + out
    refused(args, capsys, needle=needle, watch=[tmp_path, sol])
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args", [["trim", "pendulum", "--set", "Omega=5"],
                                  BASELINE[:7] + ["Omega=0.1"]], ids=["trim", "baseline"])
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


@pytest.mark.parametrize("edit, code, needle", [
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
])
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
    from regsym.codegen import write_generated
    from regsym.derive import derive
    from regsym.errors import ModelError
    from regsym.model import load_model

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
    write_generated(eqs, root=root)   # the same file again: no --force needed


def test_shipped_generated_folders_carry_their_marker():
    for folder in sorted((REPO / "generated").iterdir()):
        m = read_marker(folder)
        assert m is not None and m["kind"] == "generated" and m["source"] == f"models/{folder.name}.py", folder


# --- item 9: interrupts and the report ---------------------------------------------------------------

def _fake_grid(folder: Path, sol: Path):
    import json

    folder.mkdir()
    cells = [{"w1": 1.0, "Omega": 0.75, "mean_abs_ez": 1e-3, "training": False, "diverged": False}]
    summary = {"cells": 1, "feasible": 1, "median": 1e-3, "mean": 1e-3, "max": 1e-3, "share_diverged": 0.0,
               "share_infeasible": 0.0, "lqr": {"q": 1.0, "r": 10.0}}
    config = {"grid": {"sim": {"T": 1.0, "dt": 0.01}}, "solution": str(sol), "reference": None}
    for name, data in (("cells.json", cells), ("summary.json", summary), ("config.json", config)):
        (folder / name).write_text(json.dumps(data))


def test_interrupted_report_keeps_the_previous_report(sol, tmp_path, capsys, monkeypatch):
    import regsym.plots as plots

    grid = tmp_path / "grid"
    _fake_grid(grid, sol)
    write_tree_atomically(grid / "report", {"report.md": b"# the previous report\n", "grid.png": b"png"},
                          kind="report")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "histogram", interrupted)   # after grid.png is drawn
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


@pytest.mark.parametrize("delay", [1.0, 3.0], ids=["start-up", "solving"])
def test_sigint_during_a_run(delay, tmp_path):
    """A real Ctrl-C (SIGINT) while importing or solving: exit 130, one line, no traceback, no output."""
    out = tmp_path / "out"
    before = tree(tmp_path)
    p = subprocess.Popen([sys.executable, "-m", "regsym", "baseline", "pendulum", "--method", "taylor",
                          "--order", "30", "--set", "Omega=0.75", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    # 130 from regsym; once in a few runs on a loaded machine the interpreter instead ends by SIGINT
    # after regsym's message (cause not found; a shell shows 130 for both)
    assert p.returncode in (130, -signal.SIGINT), err
    assert "interrupted" in err and "Traceback" not in err, err
    assert tree(tmp_path) == before
