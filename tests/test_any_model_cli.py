"""simulate, grid, report, compare and train on any model (issue 11, items 7-10; issue 12, item 10).

Small Solutions of the pendulum (one error, no reference figures) and a tiny PINN (a few
seconds). Every case runs the CLI in this process.

* item 7: simulate refuses, with one line naming the Solution's folder, the point and why, to
  run a Solution where it is not valid, and grid does not simulate such cells (one warning, each
  cell's reason); ``--allow-invalid`` runs them with one warning. A ``--reference orbit`` grid
  does not use the Solution's steady state and is not refused.
* item 8: the grid's default axes come from the model (its ``exo_radius`` and ``exo_params``)
  within the Solution's region; its columns are named after the model's errors; the report
  speaks of the paper only where the model declares ``reference_figures``.
* item 9: compare finds points where both Solutions are defined in either direction.
* item 10: train reports the Adam epochs, and each phase apart.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import regsym.cli.main as cli
from regsym.errors import ModelError

REPO = Path(__file__).resolve().parent.parent
SHORT = "[sim]\nT = 0.5\n"


def run(args, capsys):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def refused(args, capsys, *needles):
    code, out, err = run(args, capsys)
    assert code == 2, (code, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("regsym: error: "), err
    assert "Traceback" not in out + err
    for n in needles:
        assert n in err, (n, err)
    return err


def warned(args, capsys, *needles):
    code, out, err = run(args, capsys)
    assert code == 0, (code, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("regsym: warning: "), err
    for n in needles:
        assert n in err, (n, err)
    return out


@pytest.fixture(scope="module")
def sols(tmp_path_factory):
    """Pendulum baselines: an orbit (r = 1, Omega = 0.75), a disc (r = 1, Omega = 0.75), a Taylor
    series of order 3 (valid only near w = 0), and a short grid config."""
    from regsym.solution.baseline.disc import solve_disc
    from regsym.solution.baseline.orbit import solve_orbit
    from regsym.solution.baseline.taylor import solve_taylor
    from regsym.symbolic.generated import load_generated

    root = tmp_path_factory.mktemp("sols")
    gen = load_generated("pendulum")
    out = {"orbit": root / "orbit", "disc": root / "disc", "taylor": root / "taylor", "root": root}
    solve_orbit(gen, radius=1.0, mu={"Omega": 0.75}).save(out["orbit"])
    solve_disc(gen, radius=1.0, mu={"Omega": 0.75}).save(out["disc"])
    with pytest.warns(UserWarning):  # the series' estimate exceeds tol inside the radius: said so
        solve_taylor(gen, order=3, mu={"Omega": 0.75}, radius=1.5).save(out["taylor"])
    (root / "short.toml").write_text(SHORT)
    (root / "outside.toml").write_text(
        "[w1]\nstart = 0.5\nstop = 1.0\nstep = 0.5\n[Omega]\nstart = 0.75\nstop = 0.75\nstep = 0.25\n" + SHORT
    )
    out["short"], out["outside"] = root / "short.toml", root / "outside.toml"
    return out


@pytest.fixture(scope="module")
def pinn(tmp_path_factory):
    """A tiny PINN of the pendulum, trained through the CLI (its printed summary kept)."""
    import contextlib
    import io

    root = tmp_path_factory.mktemp("pinn")
    cfg = root / "tiny.toml"
    cfg.write_text(
        "[network]\nhidden = [8]\n[sampling]\nn_samples = 200\n"
        '[optim]\nmethod = "mlp"\nepochs = 2\nlm_iterations = 3\nlm_polish_iterations = 0\n'
        "[validation]\nn_radius = 2\nn_mu = 2\ntol = 10.0\n"
    )
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = cli.main(["train", "pendulum", "--config", str(cfg), "--out", str(root / "pinn")])
    assert code == 0
    return root / "pinn", json.loads(buf.getvalue().strip().splitlines()[-1])


# --- item 7: simulate ---------------------------------------------------------------------------


@pytest.mark.slow
def test_simulate_inside_the_solutions_validity_runs_without_a_word(sols, tmp_path, capsys):
    code, out, err = run(
        [
            "simulate",
            sols["orbit"],
            "--set",
            "w1=1",
            "--set",
            "Omega=0.75",
            "--T",
            "0.5",
            "--json",
            "--out",
            tmp_path / "s",
        ],
        capsys,
    )
    assert code == 0 and err == "", err
    assert json.loads(out)["max_abs_error"]["e1"] < 1e-8


@pytest.mark.parametrize(
    "kind, sets, needles",
    [
        (
            "orbit",
            ["w1=0.5", "Omega=0.75"],
            ["point (w1 = 0.5, w2 = 0, Omega = 0.75)", "|w| = 0.5 is not the orbit's radius 1"],
        ),
        (
            "orbit",
            ["w1=1", "Omega=1.0"],
            ["point (w1 = 1, w2 = 0, Omega = 1)", "Omega = 1 is not the Solution's Omega = 0.75"],
        ),
        ("disc", ["w1=1.2", "Omega=0.75"], ["|w| = 1.2 is beyond the radius 1"]),
        ("taylor", ["w1=1.4", "Omega=0.75"], ["estimated error", "above the tolerance"]),
    ],
    ids=["orbit-radius", "orbit-mu", "disc-radius", "taylor-estimate"],
)
def test_simulate_outside_the_solutions_validity_is_refused(kind, sets, needles, sols, tmp_path, capsys):
    args = ["simulate", sols[kind], *[a for s in sets for a in ("--set", s)], "--T", "0.5", "--out", tmp_path / "s"]
    refused(args, capsys, str(sols[kind]), "not valid", "--allow-invalid", *needles)
    assert not (tmp_path / "s").exists()
    out = warned(args + ["--allow-invalid", "--json"], capsys, str(sols[kind]), "simulated anyway", *needles)
    assert json.loads(out)["mean_abs_error"]["e1"] is not None
    assert (tmp_path / "s" / "trace.csv").read_text().startswith("t,w1,e1,u_tau")


def test_simulate_a_pinn_outside_its_trained_range_is_refused(pinn, tmp_path, capsys):
    folder, _ = pinn
    refused(
        ["simulate", folder, "--set", "w1=0.5", "--set", "Omega=2", "--T", "0.5", "--out", tmp_path / "s"],
        capsys,
        str(folder),
        "Omega = 2 is outside the trained range [0.25, 1.5]",
    )
    refused(
        ["simulate", folder, "--set", "w1=1.6", "--set", "Omega=1", "--T", "0.5", "--out", tmp_path / "s"],
        capsys,
        str(folder),
        "|w| = 1.6 is beyond the radius 1.5",
    )


# --- item 7 and 8: grid ---------------------------------------------------------------------------


def test_grid_default_axes_come_from_the_model_within_the_solution(sols):
    from regsym.closed_loop.grid.config import GridConfig
    from regsym.closed_loop.grid.run import one_tone_axes
    from regsym.solution.loader import load_solution
    from regsym.symbolic.generated import load_generated

    heli = one_tone_axes(load_generated("helicopter"))
    defaults = GridConfig()
    for k in ("w1", "Omega"):  # the helicopter's rule gives the paper's 24 x 11 cells
        assert np.allclose(heli[k].values(), getattr(defaults, k).values()), k
    pend = load_generated("pendulum")
    ax = one_tone_axes(pend)
    assert np.isclose(ax["w1"].values()[-1], 1.5) and len(ax["w1"].values()) == 24
    assert np.allclose(ax["Omega"].values()[[0, -1]], [0.25, 1.5]) and len(ax["Omega"].values()) == 11
    disc = one_tone_axes(pend, load_solution(sols["disc"]))
    assert np.isclose(disc["w1"].values()[-1], 1.0) and np.allclose(disc["Omega"].values(), [0.75])
    orbit = one_tone_axes(pend, load_solution(sols["orbit"]))
    assert np.allclose(orbit["w1"].values(), [1.0]) and np.allclose(orbit["Omega"].values(), [0.75])


def test_grid_of_a_pendulum_orbit_uses_its_own_cell_and_error_names(sols, tmp_path, capsys):
    code, out, err = run(["grid", sols["orbit"], "--config", sols["short"], "--out", tmp_path / "g"], capsys)
    assert code == 0 and err == "", err
    summary = json.loads(out)
    assert summary["cells"] == 1 and summary["error"] == "e1" and summary["column"] == "mean_abs_e1"
    assert summary["median"] < 1e-8
    rows = list(csv.DictReader((tmp_path / "g" / "cells.csv").read_text().splitlines()))
    assert "mean_abs_e1" in rows[0] and "max_abs_e1" in rows[0] and "mean_abs_ez" not in rows[0]
    assert rows[0]["valid"] == "True"


def test_grid_with_cells_outside_the_solution_simulates_only_the_valid_ones_unless_allowed(sols, tmp_path, capsys):
    """Without --allow-invalid the cell where the Solution is not valid is not simulated (valid:
    false, the reason in the cell), one warning counts it, and the valid cell runs; with it both run."""
    args = ["grid", sols["orbit"], "--config", sols["outside"], "--out", tmp_path / "g"]
    out = warned(
        args,
        capsys,
        str(sols["orbit"]),
        "cell (w1(0), Omega) = (0.5, 0.75)",
        "|w| = 0.5 is not the orbit's radius 1",
        "1 of the 2 cells to simulate",
        "not simulated",
    )
    cells = json.loads((tmp_path / "g" / "cells.json").read_text())
    assert [c["valid"] for c in cells] == [False, True]
    assert cells[0]["mean_abs_e1"] is None and cells[0]["reason"].startswith("not simulated: the Solution is not valid")
    assert cells[1]["mean_abs_e1"] is not None and cells[1]["mean_abs_e1"] < 1e-8
    s = json.loads(out)
    assert s["simulated_ok"] == 1 and s["not_simulated_invalid"] == 1 and s["feasible"] == 2
    args[-1] = tmp_path / "g2"
    out = warned(args + ["--allow-invalid"], capsys, "1 of the 2 cells", "simulated anyway", "valid: false")
    cells = json.loads((tmp_path / "g2" / "cells.json").read_text())
    assert [c["valid"] for c in cells] == [False, True] and json.loads(out)["simulated_ok"] == 2
    # a Taylor series beyond where its estimate is within tol: those cells not simulated, said why
    warned(
        ["grid", sols["taylor"], "--config", sols["short"], "--out", tmp_path / "t"],
        capsys,
        str(sols["taylor"]),
        "estimated error",
    )


def test_reference_orbit_grid_is_not_refused(sols, tmp_path, capsys):
    code, out, err = run(
        ["grid", sols["orbit"], "--config", sols["outside"], "--reference", "orbit", "--out", tmp_path / "g"], capsys
    )
    assert code == 0 and "warning" not in err, err
    s = json.loads(out)
    assert s["cells"] == 2 and s["feasible"] == 2 and s["median"] < 1e-8


def test_report_of_a_model_without_reference_figures(sols, tmp_path, capsys):
    g = tmp_path / "g"
    assert run(["grid", sols["disc"], "--config", sols["short"], "--out", g], capsys)[0] == 0
    summary = json.loads((g / "summary.json").read_text())
    assert summary["cells"] == 24 and summary["feasible"] == 24  # r = 1/24 .. 1 at Omega = 0.75
    code, out, err = run(["report", g], capsys)
    assert code == 0, err
    text = (g / "report" / "report.md").read_text()
    for word in ("paper", "vertical", "e_z", "times below"):
        assert word not in text, word
    assert "median of mean abs error e1" in text and "|e1|" in text
    traces = sorted(p.name for p in (g / "report").glob("trace_*.png"))
    assert len(traces) == 2 and all("Omega_0.75" in n for n in traces), traces  # cells of the grid
    assert "Omega = 0.75" in text  # the Solution's own mu for the maps and the residual


def test_model_reference_figures_and_error_names_are_checked(tmp_path):
    from regsym.symbolic.model import load_model

    base = (REPO / "models" / "pendulum.py").read_text()
    cases = [
        ("error_names = ['a', 'b']\n", "error_names", "one per row of h"),
        ("error_names = ['worst']\n", "error_names", "not a valid name"),
        ("reference_figures = {'error': 'e2', 'median_mean_abs_error': 1e-2}\n", "reference_figures['error']", "e2"),
        ("reference_figures = {'error': 'e1'}\n", "reference_figures", "lacks 'median_mean_abs_error'"),
        (
            "reference_figures = {'error': 'e1', 'median_mean_abs_error': -1}\n",
            "reference_figures['median_mean_abs_error']",
            "is not valid",
        ),
        (
            "reference_figures = {'error': 'e1', 'median_mean_abs_error': 1, 'colour': 'red'}\n",
            "reference_figures['colour']",
            "unknown key",
        ),
    ]
    for k, (extra, item, needle) in enumerate(cases):
        path = tmp_path / f"m{k}" / "pendulum.py"
        path.parent.mkdir()
        path.write_text(base + extra)
        with pytest.raises(ModelError) as exc:
            load_model(path)
        assert exc.value.item == item and needle in str(exc.value), str(exc.value)
    path = tmp_path / "ok" / "pendulum.py"
    path.parent.mkdir()
    path.write_text(
        base + "error_names = ['e_theta']\nreference_figures = {'error': 'e_theta', "
        "'median_mean_abs_error': 1e-3, 'unit': 'rad', 'showcase': [(1.0, 0.75)]}\n"
    )
    m = load_model(path)
    assert m.error_names == ("e_theta",) and m.reference_figures["showcase"] == [[1.0, 0.75]]


def test_helicopter_declares_the_papers_figures():
    from regsym.closed_loop.grid.run import headline_error
    from regsym.symbolic.generated import error_names, load_generated

    meta = load_generated("helicopter").meta
    assert error_names(meta) == ["ex", "ey", "ez"] and headline_error(meta) == "ez"
    fig = meta["reference_figures"]
    assert fig["median_mean_abs_error"] == 1e-2 and fig["unit"] == "m"
    assert headline_error(load_generated("poly_cascade").meta) == "worst"  # two errors, no figures


# --- item 9: compare ----------------------------------------------------------------------------


def test_compare_a_baseline_at_an_untrained_omega_with_a_pinn(pinn, tmp_path, capsys):
    from regsym.solution.baseline.orbit import solve_orbit
    from regsym.symbolic.generated import load_generated

    folder, _ = pinn
    orb = tmp_path / "orb"
    solve_orbit(load_generated("pendulum"), radius=0.9, mu={"Omega": 0.6}).save(orb)  # neither a node nor a sample
    for a, b in ((folder, orb), (orb, folder)):
        code, out, err = run(["compare", a, "--reference", b, "--json"], capsys)
        assert code == 0, err
        res = json.loads(out)
        assert res["points"] == 128 and [g["mu"] for g in res["by_orbit"]] == [[0.6]]
        assert [g["radius"] for g in res["by_orbit"]] == [0.9]


# --- item 10: train -----------------------------------------------------------------------------


def test_train_reports_the_adam_epochs_and_each_phase(pinn):
    _, summary = pinn
    assert summary["epochs"] == 2
    assert summary["phases"][0] == {"phase": "adam", "epochs": 2}
    assert [p["phase"] for p in summary["phases"]] == ["adam", "lm"] and "iterations" in summary["phases"][1]
