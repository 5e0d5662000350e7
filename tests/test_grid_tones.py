"""The closed-loop grid and its report for a model of several tones and biases: cells over any of
its exosystem states and parameters (the grid config's [axes] table), each run following its torus,
checked against two independent steady states (the exact polynomial series and torus collocation),
and the refusals that keep one-tone and several-tone configs apart."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_torus import SQUARE, _derived, sylvester_pi_z

from regsym.closed_loop.grid.cells import grid_cells, run_points
from regsym.closed_loop.grid.config import ExoAxes, GridConfig, Sim, load_grid_config
from regsym.closed_loop.grid.run import default_axes, run_grid
from regsym.errors import InputError
from regsym.solution.baseline.common import exo_flow
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.protocol import steady_state

MU = {"Om1": 0.6, "Om2": 1.1}


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    return _derived(tmp_path_factory.mktemp("square"), "two_tone_square", SQUARE)


def _config(axes: dict, T: float = 6.0) -> GridConfig:
    return GridConfig(axes=ExoAxes.from_mapping(axes, "test"), sim=Sim(T=T, dt=0.01))


def test_cells_are_every_combination_of_the_axes_first_fastest(square):
    _, g = square
    cfg = _config({"w1": {"start": 0.2, "stop": 0.6, "step": 0.2}, "b": 0.1, "Om1": 0.6, "Om2": 1.0})
    cells = grid_cells(g, cfg)
    assert len(cells) == 3 and cells.varying == ["w1"]
    assert cells.names == ["w1", "w2", "w3", "w4", "b", "Om1", "Om2"]
    assert np.allclose(cells.w0, [[0.2, 0, 0, 0, 0.1], [0.4, 0, 0, 0, 0.1], [0.6, 0, 0, 0, 0.1]])
    assert np.allclose(cells.mu, [[0.6, 1.0]] * 3)
    two_axes = {
        "w1": {"start": 0.2, "stop": 0.4, "step": 0.2},
        "Om1": 0.6,
        "Om2": {"start": 1.0, "stop": 1.2, "step": 0.2},
    }
    two = grid_cells(g, _config(two_axes))
    assert [tuple(v) for v in two.values[:, [0, 6]]] == [(0.2, 1.0), (0.4, 1.0), (0.2, 1.2), (0.4, 1.2)]
    with pytest.raises(InputError, match="axes.Om2: every exosystem parameter needs an axis or a value"):
        grid_cells(g, _config({"Om1": 0.6}))
    with pytest.raises(InputError, match="axes.q: not an exosystem state or parameter"):
        grid_cells(g, _config({"q": 1.0, "Om1": 0.6, "Om2": 1.0}))


def test_a_runs_points_lie_on_the_torus_its_flow_keeps(square):
    """run_points of a cell and the exact flow from its w(0) lie on the same torus: each tone's radius
    and the bias are those of w(0), and the flow solves w' = S w (checked by finite differences)."""
    _, g = square
    w0, mu = np.array([0.3, -0.4, 0.2, 0.1, 0.25]), np.array([0.6, 1.1])
    w, m = run_points(g, w0, mu)
    assert len(w) > 100 and np.allclose(m, mu)
    assert np.allclose(np.hypot(w[:, 0], w[:, 1]), 0.5) and np.allclose(np.hypot(w[:, 2], w[:, 3]), np.hypot(0.2, 0.1))
    assert np.allclose(w[:, 4], 0.25)
    t = np.array([0.0, 1.0, 1.0 + 1e-6])
    W = exo_flow(g, w0, mu, t)
    assert np.allclose(W[0], w0)
    S = np.zeros((5, 5))
    S[0, 1], S[1, 0], S[2, 3], S[3, 2] = 0.6, -0.6, 1.1, -1.1
    assert np.allclose((W[2] - W[1]) / 1e-6, S @ W[1], atol=1e-5)


def test_the_grid_of_the_exact_series_and_of_torus_collocation_agree_cell_by_cell(square):
    """The series of degree 2 is the exact steady state (a quadratic form, scipy's Sylvester); torus
    collocation (the grid's reference) is another method. Over cells of two tones' amplitudes and
    the bias, both closed loops stay on the manifold (x(0) = pi(w(0))): their errors are round-off
    and RK4's, and agree cell by cell."""
    _, g = square
    sol = solve_taylor(g, order=2, mu=MU)
    w = np.array([[0.5, 0.1, 0.3, -0.2, 0.2]])
    assert np.isclose(steady_state(sol, w, np.array([[0.6, 1.1]]))["z"][0], sylvester_pi_z(w, 0.6, 1.1)[0])
    axes = {
        "w1": {"start": 0.5, "stop": 1.0, "step": 0.5},
        "w3": {"start": 0.3, "stop": 0.6, "step": 0.3},
        "b": {"start": -0.4, "stop": 0.4, "step": 0.8},
        "Om1": 0.6,
        "Om2": 1.1,
    }
    cfg = _config(axes)
    out = run_grid(g, sol, cfg, invalid="refuse", where="series")
    ref = run_grid(g, sol, cfg, reference="orbit")
    assert out["summary"]["cells"] == ref["summary"]["cells"] == 8
    assert out["summary"]["axes"] == ["w1", "w3", "b"] and out["summary"]["feedforward"]["kind"] == "stages"
    assert ref["summary"]["feedforward"]["kind"] == "torus"
    for a, b in zip(out["cells"], ref["cells"]):
        assert (a["w1"], a["w3"], a["b"]) == (b["w1"], b["w3"], b["b"])
        assert a["valid"] is True and not a["diverged"] and not b["diverged"]
        assert a["mean_abs_e1"] < 1e-9 and b["mean_abs_e1"] < 1e-9
        assert abs(a["mean_abs_e1"] - b["mean_abs_e1"]) < 1e-10
    # each run follows the torus of its cell's named values: w(t) against the exact flow from them
    from regsym.closed_loop.report import traces_at

    cells = grid_cells(g, cfg)
    tr = traces_at(sol, cells.w0, cells.mu, cfg.sim, cfg.lqr, cfg.stabilizer)
    for k, c in enumerate(out["cells"]):
        w0 = np.array([c[n] for n in ("w1", "w2", "w3", "w4", "b")])
        flow = exo_flow(g, w0, np.array([c["Om1"], c["Om2"]]), tr["t"])
        assert np.abs(tr["w_lines"]["w3"][k] - flow[:, 2]).max() < 1e-8
        assert np.abs(tr["w_lines"]["b"][k] - c["b"]).max() == 0
    # a wrong steady state is seen: the series at another frequency (Om2 = 1.3) on these cells
    wrong = run_grid(g, solve_taylor(g, order=2, mu={"Om1": 0.6, "Om2": 1.3}), cfg)
    assert all(c["valid"] is False for c in wrong["cells"])
    assert min(c["mean_abs_e1"] for c in wrong["cells"]) > 1e-3


def test_default_axes_of_a_several_tone_model_are_its_frequencies(square):
    _, g = square
    ax = default_axes(g)
    assert isinstance(ax, ExoAxes)
    v = ax.values()
    assert v["w1"].tolist() == [0.5] and v["w3"].tolist() == [0.3] and v["b"].tolist() == [0.0]
    assert np.allclose(v["Om1"][[0, -1]], [0.5, 0.8]) and len(v["Om1"]) == 11 and len(v["Om2"]) == 11
    series = default_axes(g, solve_taylor(g, order=2, mu=MU))  # at one mu: its frequencies, both amplitudes
    assert isinstance(series, ExoAxes)
    sv = series.values()
    assert sv["Om1"].tolist() == [0.6] and sv["Om2"].tolist() == [1.1]
    assert np.allclose(sv["w1"][[0, -1]], [1 / 12, 1.0]) and np.allclose(sv["w3"][[0, -1]], [0.05, 0.6])
    assert len(grid_cells(g, GridConfig(axes=series))) == 144
    # a torus Solution's default grid is its own torus, where it is valid
    from regsym.solution.baseline.torus import solve_torus

    torus = solve_torus(g, radii=[0.8, 0.4], mu=MU, bias={"b": 0.2})
    own = default_axes(g, torus)
    assert isinstance(own, ExoAxes)
    tv = own.values()
    got = [tv[n].tolist() for n in ("w1", "w2", "w3", "w4", "b", "Om1", "Om2")]
    assert got == [[0.8], [0.0], [0.4], [0.0], [0.2], [0.6], [1.1]]
    out = run_grid(g, torus, GridConfig(axes=own, sim=Sim(T=1.0)), invalid="refuse", where="t")
    assert out["cells"][0]["valid"] is True and out["summary"]["median"] < 1e-9


def test_grid_and_report_commands_on_a_several_tone_model(square, tmp_path):
    """`regsym grid` of a series of two tones and a bias with a config's [axes] over both
    amplitudes, its saved config read back, `regsym report` of it; the configs refused by name."""
    path, g = square
    env = {**os.environ, "REGSYM_GENERATED": str(path.parent / "gen")}

    def regsym(*args):
        cmd = [sys.executable, "-m", "regsym", *map(str, args)]
        return subprocess.run(cmd, capture_output=True, text=True, env=env)

    sol_dir = tmp_path / "series"
    solve_taylor(g, order=2, mu=MU).save(sol_dir)
    cfg = tmp_path / "g.toml"
    cfg.write_text(
        "[axes]\nw1 = {start = 0.5, stop = 1.0, step = 0.5}\nw3 = {start = 0.2, stop = 0.4, step = 0.2}\n"
        "[sim]\nT = 3.0\n"
    )
    run = regsym("grid", sol_dir, "--config", cfg, "--out", tmp_path / "grid")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert summary["cells"] == 4 and summary["axes"] == ["w1", "w3"] and summary["median"] < 1e-9
    saved = json.loads((tmp_path / "grid" / "config.json").read_text())["grid"]
    assert saved["axes"]["w1"] == {"start": 0.5, "stop": 1.0, "step": 0.5} and saved["axes"]["Om1"] == 0.6
    series_axes = default_axes(g, solve_taylor(g, order=2, mu=MU))
    assert GridConfig.from_mapping(saved).axes == load_grid_config(cfg, axes=series_axes).axes
    run = regsym("report", tmp_path / "grid")
    assert run.returncode == 0, run.stderr
    text = (tmp_path / "grid" / "report" / "report.md").read_text()
    assert "Grid: 4 cells (w1 x w3; w2 = 0, w4 = 0, b = 0, Om1 = 0.6, Om2 = 1.1)" in text
    figs = sorted(p.name for p in (tmp_path / "grid" / "report").glob("*.png"))
    assert "grid.png" in figs and "learned_maps.png" in figs and any(f.startswith("trace_w1_") for f in figs)
    # the file's [axes] order is the cells' (its first entry varies fastest), whatever the defaults' order
    cfg.write_text("[axes]\nOm2 = {start = 1.0, stop = 1.2, step = 0.2}\nw3 = {start = 0.2, stop = 0.4, step = 0.2}\n")
    cells = grid_cells(g, load_grid_config(cfg, axes=series_axes))
    assert cells.varying[:2] == ["Om2", "w3"] and cells.mu[1, 1] == 1.2 and cells.w0[1, 2] == 0.2
    # the refusals: a one-tone section on this model, a name that is not the model's, a bad axis
    for body, needle in (
        ("[w1]\nstart = 0.5\n", "w1: a section of a one-tone model's grid"),
        ("[axes]\nq = 1.0\n", "axes.q: not an exosystem state or parameter"),
        ("[axes]\nw1 = {start = 0.5, stop = 1.0}\n", "axes.w1: an axis needs exactly start, stop and step"),
        ("[axes]\nw1 = {start = 0.5, stop = 0.1, step = 0.1}\n", "axes.w1.stop"),
    ):
        cfg.write_text(body)
        run = regsym("grid", sol_dir, "--config", cfg, "--out", tmp_path / "bad")
        assert run.returncode == 2 and needle in run.stderr, run.stderr
        assert not (tmp_path / "bad").exists()
    run = regsym("grid", sol_dir, "--reference", "orbit", "--bounded", "--out", tmp_path / "bad")
    assert run.returncode == 2 and "--bounded (the best bounded trajectory" in run.stderr, run.stderr
    assert "supports one tone" in run.stderr and not (tmp_path / "bad").exists()


def test_a_one_tone_grid_config_has_no_axes_table(tmp_path):
    from regsym.closed_loop.grid.run import one_tone_axes
    from regsym.symbolic.generated import load_generated

    path = tmp_path / "g.toml"
    path.write_text("[axes]\nw1 = 1.0\n")
    with pytest.raises(InputError, match=r"axes: unknown config section \(have w1, Omega, sim"):
        load_grid_config(path, axes=one_tone_axes(load_generated("helicopter")))
    assert "axes" not in GridConfig().as_dict()  # a one-tone grid saves its config as before
