"""Faults on the edges (issue 23, items 2 and 6): a model structure regsym does not support, a
model file that ends the process, a scheduler that does not speak Dask, work past its limits,
and input paths that are not regular files. Each is exit 2 with one line naming where and what."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import regsym.cli.main as cli

REPO = Path(__file__).resolve().parent.parent

TOY = """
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

# a tone plus a constant bias: w3' = 0, the error follows w1 + w3
BIASED = (
    TOY
    + """
w3 = sp.Symbol("w3")
exo_states = [w1, w2, w3]
s = [Omega * w2, -Omega * w1, 0 * w3]
h = [x1 - w1 - w3]
"""
)


def run(args, capsys):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def refused(args, capsys, *needles):
    """exit 2 with one line, 'regsym: error: ...', holding every needle."""
    code, out, err = run(args, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("regsym: error: "), (code, err)
    for n in needles:
        assert n in err, (n, err)
    return err


def write_model(folder: Path, text: str, name: str) -> Path:
    p = folder / f"{name}.py"
    p.write_text(textwrap.dedent(text))
    return p


@pytest.fixture(scope="module")
def orbit(tmp_path_factory):
    """The pendulum's orbit collocation at r = 1, Omega = 0.75, and a two-cell grid config on it."""
    from regsym.solution.baseline.orbit import solve_orbit
    from regsym.symbolic.generated import load_generated

    root = tmp_path_factory.mktemp("edges")
    solve_orbit(load_generated("pendulum"), radius=1.0, mu={"Omega": 0.75}).save(root / "orbit")
    (root / "grid.toml").write_text(
        "[w1]\nstart = 1.0\nstop = 1.0\nstep = 1.0\n[Omega]\nstart = 0.75\nstop = 0.75\nstep = 1.0\n[sim]\nT = 0.5\n"
    )
    return root


# --- item 2: what the model's structure does not support ---------------------------------------------


def test_derive_refuses_a_bias_without_its_range_naming_the_file(tmp_path, capsys):
    path = write_model(tmp_path, BIASED, "edges_biased_tone")
    try:
        refused(["derive", path], capsys, str(path), "exo_bias", "the bias state w3 needs its range")
    finally:  # today's code derives it into the repository's generated/
        shutil.rmtree(REPO / "generated" / "edges_biased_tone", ignore_errors=True)


def test_a_tone_and_a_bias_derive_and_are_refused_by_the_one_tone_solvers(tmp_path, capsys, monkeypatch):
    """A tone plus a bias (with its range) derives; the commands that solve one tone of two states
    only (orbit and disc collocation; the PINN, Taylor and torus take it since 2026-12-24) refuse it
    by name (not an IndexError in the generated reconstruction), and write nothing."""
    import regsym.symbolic.generated
    import regsym.symbolic.model
    from regsym.symbolic.codegen import write_generated
    from regsym.symbolic.derive import derive

    path = write_model(tmp_path, BIASED + "exo_bias = {w3: (-1, 1)}\n", "biased")
    write_generated(derive(regsym.symbolic.model.load_model(path)), root=tmp_path / "gen")
    monkeypatch.setattr(regsym.symbolic.generated, "GENERATED_DIR", tmp_path / "gen")
    refused(
        ["baseline", path, "--method", "disc", "--radius", "1", "--set", "Omega=0.8", "--out", tmp_path / "d"],
        capsys,
        "supports one tone",
        "1 bias",
    )
    assert not (tmp_path / "d").exists()
    refused(
        ["baseline", path, "--method", "orbit", "--radius", "1", "--set", "Omega=0.8", "--out", tmp_path / "o"],
        capsys,
        "the orbit collocation supports one tone",
        "torus",
    )
    assert not (tmp_path / "o").exists()


# --- item 6: a model file that ends the process ---------------------------------------------------------


def test_derive_of_a_model_file_calling_os_exit_is_exit_2(tmp_path):
    """In a child process of its own: today's regsym ends with the file's exit status 0."""
    path = write_model(tmp_path, TOY + "\nimport os\nos._exit(0)\n", "edges_exits")
    try:
        r = subprocess.run(
            [sys.executable, "-m", "regsym", "derive", str(path)], capture_output=True, text=True, timeout=120
        )
        assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
        assert str(path) in r.stderr and "ended the process (exit status 0" in r.stderr, r.stderr
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    finally:
        shutil.rmtree(REPO / "generated" / "edges_exits", ignore_errors=True)


@pytest.mark.parametrize(
    "tail, needle",
    [
        ("import os, signal\nos.kill(os.getpid(), signal.SIGKILL)", "killed by signal SIGKILL"),
        ("import ctypes\nctypes.CDLL(None)._exit(3)", "ended the process (exit status 3"),
        ("import os\nos.execv('/bin/true', ['true'])", "ended the process (exit status 0"),
    ],
    ids=["sigkill", "libc-exit", "exec"],
)
def test_a_model_file_that_ends_its_process_is_a_model_error(tail, needle, tmp_path):
    import regsym.symbolic.model
    from regsym.errors import ModelError
    from regsym.symbolic.model import load_model
    from regsym.symbolic.model_import import can_fork

    # a regsym that imports model files in its own process would end pytest with the file
    assert getattr(regsym.symbolic.model, "run_in_child", None) is not None, "model files are not imported in a child"
    if not can_fork():
        pytest.skip("the model file is imported in this process here (no fork)")

    path = write_model(tmp_path, TOY + "\n" + tail + "\n", "ends")
    with pytest.raises(ModelError) as info:
        load_model(path)
    assert info.value.item == "file" and needle in info.value.problem and str(path) in str(info.value)


def test_a_model_file_imported_in_the_child_gives_the_same_model_and_prints_once(tmp_path, capfd):
    from regsym.symbolic.model import load_model

    path = write_model(tmp_path, TOY + "\nprint('hello from the model')\n", "chatty")
    m = load_model(path)
    assert [str(x) for x in m.states] == ["x1", "x2"] and {str(k): v for k, v in m.params.items()} == {"a": 2.0}
    assert capfd.readouterr().out.count("hello from the model") == 1


# --- item 6: a scheduler that does not speak Dask ---------------------------------------------------------


class _Server:
    """A TCP server on localhost that answers every connection with ``answer`` (None: nothing)."""

    def __init__(self, answer: bytes | None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.answer, self.conns = answer, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            if self.answer is not None:
                try:
                    c.sendall(self.answer)
                except OSError:
                    pass

    def close(self):
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.fixture()
def sweep_file(tmp_path):
    p = tmp_path / "sweep.toml"
    p.write_text(
        '[[job]]\nname = "orbit"\ncommand = "baseline"\nmodel = "pendulum"\nmethod = "orbit"\n'
        "radius = 1.0\nset = { Omega = 0.75 }\n"
    )
    return p


@pytest.mark.parametrize(
    "answer, needle",
    [
        (b"HTTP/1.1 400 Bad Request\r\n\r\n" * 3, "does not speak Dask's protocol"),  # an 'exbibytes' frame
        (b"\xff" * 64, "does not speak Dask's protocol"),
        (None, "no Dask handshake within 1 s"),  # accepts and says nothing
    ],
    ids=["http", "ff-bytes", "silent"],
)
def test_a_scheduler_that_is_not_dask_is_exit_2_in_bounded_time(
    answer, needle, sweep_file, tmp_path, capsys, monkeypatch
):
    import regsym.sweep.run

    monkeypatch.setattr(regsym.sweep.run, "SCHEDULER_TIMEOUT", 1.0)
    server = _Server(answer)
    try:
        t0 = time.monotonic()
        refused(
            ["sweep", sweep_file, "--out", tmp_path / "out", "--scheduler", server.address],
            capsys,
            "--scheduler",
            server.address,
            needle,
        )
        assert time.monotonic() - t0 < 15
    finally:
        server.close()


def test_a_scheduler_address_that_is_not_one_is_refused(sweep_file, tmp_path, capsys):
    refused(
        ["sweep", sweep_file, "--out", tmp_path / "out", "--scheduler", "tcp://localhost"],
        capsys,
        "tcp://localhost",
        "not a scheduler address",
    )


# --- item 6: work sizes: an estimate, a limit, progress, bounded memory ------------------------------------


def test_simulate_past_its_step_limit_needs_force(orbit, tmp_path, capsys, monkeypatch):
    import regsym.work

    monkeypatch.setattr(regsym.work, "SIMULATE_MAX_STEPS", 100)
    args = ["simulate", orbit / "orbit", "--set", "w1=1", "--set", "Omega=0.75", "--T", "2", "--out", tmp_path / "s"]
    refused(args, capsys, "200 RK4 steps", "more than 100 steps", "docs/budgets.md", "--force")
    assert not (tmp_path / "s").exists()
    code, _, err = run(args + ["--force"], capsys)
    assert code == 0 and err == "", err


def test_grid_past_its_cell_limit_is_refused_before_it_starts(orbit, tmp_path, capsys, monkeypatch):
    import regsym.closed_loop.grid.run
    import regsym.work

    monkeypatch.setattr(regsym.work, "GRID_MAX_CELLS", 0)
    monkeypatch.setattr(regsym.closed_loop.grid.run, "run_grid", lambda *a, **k: pytest.fail("the grid started"))
    refused(
        ["grid", orbit / "orbit", "--config", orbit / "grid.toml", "--out", tmp_path / "g"],
        capsys,
        str(orbit / "grid.toml"),
        "1 cells x 50 RK4 steps",
        "more than 0 cells",
        "--force",
    )


def test_a_large_grid_says_its_size_before_it_starts(orbit, tmp_path, capsys, monkeypatch):
    import regsym.work

    monkeypatch.setattr(regsym.work, "GRID_SAY_CELL_STEPS", 10)
    code, out, err = run(["grid", orbit / "orbit", "--config", orbit / "grid.toml", "--out", tmp_path / "g"], capsys)
    assert code == 0 and err.splitlines()[0] == "regsym grid: 1 cells x 50 RK4 steps = 50 cell-steps", err
    assert json.loads(out)["cells"] == 1


def test_eval_past_its_point_limit_needs_force(orbit, tmp_path, capsys, monkeypatch):
    import regsym.work

    pts = tmp_path / "p.csv"
    pts.write_text("w1,w2,Omega\n1,0,0.75\n0,1,0.75\n0.6,0.8,0.75\n")
    monkeypatch.setattr(regsym.work, "EVAL_MAX_POINTS", 2)
    refused(["eval", orbit / "orbit", "--points", pts], capsys, str(pts), "3 points", "more than 2 points", "--force")
    code, out, _ = run(["eval", orbit / "orbit", "--points", pts, "--json", "--force"], capsys)
    assert code == 0 and len(json.loads(out)["points"]) == 3


def test_eval_in_chunks_gives_what_one_pass_gives_and_holds_a_chunk_at_a_time(orbit, tmp_path, capsys, monkeypatch):
    import regsym.solution.protocol
    import regsym.work

    pts = tmp_path / "p.csv"
    rows = [(1, 0), (0, 1), (0.6, 0.8), (0.5, 0.5), (-0.8, 0.6), (0, -1), (2, 0)]  # two off the orbit
    pts.write_text("w1,w2,Omega\n" + "".join(f"{a},{b},0.75\n" for a, b in rows))
    args = ["eval", orbit / "orbit", "--points", pts, "--json"]
    code, whole, _ = run(args, capsys)
    assert code == 0
    sizes = []
    steady_state = regsym.solution.protocol.steady_state

    def counted(sol, w, mu):
        sizes.append(len(w))
        return steady_state(sol, w, mu)

    monkeypatch.setattr(regsym.solution.protocol, "steady_state", counted)
    monkeypatch.setattr(regsym.work, "EVAL_CHUNK", 3)
    monkeypatch.setattr(regsym.work, "EVAL_SAY_POINTS", 5)
    code, chunked, err = run(args, capsys)
    assert code == 0 and sizes == [3, 3, 1]
    assert err == "regsym eval: 7 points in 3 chunk(s) of at most 3\n", err
    got, want = json.loads(chunked), json.loads(whole)
    assert got.keys() == want.keys() and got["model"] == want["model"]
    for p, q in zip(got["points"], want["points"], strict=True):  # the same to round-off (batch sizes differ)
        assert p.keys() == q.keys()
        for k in p:
            assert p[k] == pytest.approx(q[k], rel=1e-12, abs=1e-15) if isinstance(q[k], float) else p[k] == q[k], k
    got = got["points"]
    assert [p["valid"] for p in got] == [True, True, True, False, True, True, False]
    assert "outside the region" in got[3]["reason"]
    code, text, _ = run(args[:-1], capsys)  # the plain listing, one point a line
    assert code == 0 and len(text.splitlines()) == 7 and text.startswith("{'w1': 1.0")


def test_simulate_reports_progress_of_its_steps(gen):
    from regsym.closed_loop.simulate import simulate

    g = gen("pendulum")
    events = []
    simulate(g, _pendulum_ff, np.zeros((1, 2)), [[1.0, 0.0]], [[0.75]], T=2.5, dt=0.01, progress=events.append)
    assert [e["step"] for e in events] == [100, 200, 250] and all(e["of"] == 250 for e in events)
    assert {e["phase"] for e in events} == {"simulation"}


def _pendulum_ff(w, mu):
    """The pendulum's exact steady state (models/pendulum.py's closed form) as a feedforward."""
    import torch

    w1, w2, om = w[:, 0], w[:, 1], mu[:, 0]
    M, lg, b, g = 1.2, 0.5, 0.3, 9.81
    c = M * lg**2 * (-(om**2) * w1 + (g / lg) * torch.sin(w1)) + b * om * w2
    return torch.stack([w1, om * w2], -1), c[:, None]


def test_progress_lines_start_after_a_few_seconds_then_come_every_few_more():
    import io

    from regsym.cli.progress import Progress

    now = [0.0]
    buf = io.StringIO()
    p = Progress("grid", stream=buf, clock=lambda: now[0])
    for t, k in [(1, 10), (2, 20), (6, 60), (8, 80), (17, 170), (18, 180)]:
        now[0] = t
        p({"phase": "simulation", "step": k, "of": 200})
    now[0] = 19
    p({"phase": "simulation", "step": 200, "of": 200})  # the end of a phase that spoke
    now[0] = 20
    p({"phase": "report", "cell": 3, "of": 3})  # a phase seen only at its end: nothing
    lines = buf.getvalue().splitlines()
    assert lines == [
        "regsym grid: simulation: step 60 of 200 (30 %), 6 s so far, about 14 s left",
        "regsym grid: simulation: step 170 of 200 (85 %), 17 s so far, about 3 s left",
        "regsym grid: simulation: step 200 of 200 (100 %), 19 s so far",
    ], lines
    quiet = io.StringIO()
    q = Progress("eval", stream=quiet, clock=lambda: 1.0)
    q({"phase": "evaluation", "point": 1, "of": 2})
    assert quiet.getvalue() == ""  # a command that ends within seconds prints nothing


# --- item 6: an input path that is not a regular file --------------------------------------------------------


@pytest.fixture()
def odd_paths(tmp_path):
    d = tmp_path / "folder.csv"
    d.mkdir()
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    dangling = tmp_path / "link.csv"
    dangling.symlink_to(tmp_path / "gone.csv")
    return {
        "folder": (d, "is a folder"),
        "fifo": (fifo, "is a FIFO (named pipe)"),
        "device": (Path("/dev/null"), "is a character device"),
        "dangling": (dangling, "is a symbolic link to"),
    }


@pytest.mark.parametrize("kind", ["folder", "fifo", "device", "dangling"])
def test_a_points_file_that_is_not_a_file_says_what_it_is(kind, odd_paths, orbit, capsys):
    path, what = odd_paths[kind]
    err = refused(["eval", orbit / "orbit", "--points", path], capsys, str(path), what)
    assert "no such" not in err


@pytest.mark.parametrize("kind", ["folder", "fifo", "device"])
def test_config_and_sweep_files_that_are_not_files_say_what_they_are(kind, odd_paths, orbit, tmp_path, capsys):
    path, what = odd_paths[kind]
    refused(
        ["grid", orbit / "orbit", "--config", path, "--out", tmp_path / "g"], capsys, what, "not a grid config file"
    )
    refused(["train", "pendulum", "--config", path, "--out", tmp_path / "p"], capsys, what, "not a config file")
    refused(["sweep", path, "--out", tmp_path / "s"], capsys, what, "not a sweep file")
    refused(["derive", path], capsys, what, "not a model file")


def test_a_missing_file_is_still_no_such_file(orbit, tmp_path, capsys):
    refused(["eval", orbit / "orbit", "--points", tmp_path / "none.csv"], capsys, "no such points file")
    refused(["sweep", tmp_path / "none.toml", "--out", tmp_path / "s"], capsys, "no such sweep file")


@pytest.mark.parametrize("cmd", [["trim"], ["baseline", "--method", "orbit", "--radius", "0.3", "--set", "Omega=0.75"]])
def test_a_jacobian_that_is_not_finite_at_the_trim_is_a_numerical_failure(tmp_path, capsys, monkeypatch, cmd):
    """exp(-1/x1^2) is smooth, but its derivative evaluates to nan at x1 = 0: exit 3 naming the
    Jacobian, not numpy's 'SVD did not converge' traceback."""
    import regsym.symbolic.generated
    from regsym.symbolic.codegen import write_generated
    from regsym.symbolic.derive import derive
    from regsym.symbolic.model import load_model

    path = write_model(tmp_path, TOY.replace("-a * x1 + u1", "-a * x1 + u1 - sp.exp(-1 / x1**2)"), "edges_flat")
    write_generated(derive(load_model(path)), root=tmp_path / "gen")
    monkeypatch.setattr(regsym.symbolic.generated, "GENERATED_DIR", tmp_path / "gen")
    args = [cmd[0], path, *cmd[1:]] + (["--out", tmp_path / "o"] if cmd[0] == "baseline" else [])
    code, out, err = run(args, capsys)
    assert code == 3 and "Traceback" not in out + err, err
    assert "Jacobian of the equations holds" in err and "non-finite" in err, err
