"""A family of plants: a plant parameter with a range (the model's ``family``) becomes a column of
mu, so every solver solves at any member and the PINN learns over the family. Checked against the
closed-form steady state of models/family_toy.py, whose dependence on the parameter is rational,
not polynomial:

    x1' = a u1 + sin(x1),  z' = -a z + x1,  e = x1 - w1,  w' = Omega (w2, -w1)

    pi_x1 = w1,  c = (Omega w2 - sin w1) / a,  pi_z = (a w1 - Omega w2) / (a^2 + Omega^2).
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_torus import _derived

from regsym.errors import ModelError
from regsym.paths import MODELS_DIR
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.protocol import steady_state

FAMILY = (MODELS_DIR / "family_toy.py").read_text()  # the shipped model (its variants below)


def closed_form(w, om, a):
    """(x1, z, u1) of the steady state at points w [N, 2], frequency om and member a."""
    w1, w2 = w[:, 0], w[:, 1]
    return w1, (a * w1 - om * w2) / (a**2 + om**2), (om * w2 - np.sin(w1)) / a


@pytest.fixture(scope="module")
def family():
    from regsym.symbolic.generated import load_generated

    return MODELS_DIR / "family_toy.py", load_generated("family_toy")


def test_a_family_parameter_is_a_column_of_mu_with_its_nominal_value(family):
    _, g = family
    assert g.meta["exo_params"] == ["Omega", "a"] and g.meta["exo_param_ranges"]["a"] == [0.5, 2.0]
    assert g.family == {"a": 1.0}
    from regsym.solution.steady import mu_vector, trim

    assert mu_vector(g, {"Omega": 0.7}).tolist() == [0.7, 1.0]  # left out: the nominal member
    t = trim(g, {"Omega": 0.7, "a": 1.6})
    assert t["a"] == 1.6 and abs(t["u1"]) < 1e-14 and abs(t["z"]) < 1e-14


@pytest.mark.parametrize("a", [0.6, 1.0, 1.8])
def test_baselines_at_three_members_are_the_closed_form(family, a):
    _, g = family
    rng = np.random.default_rng(1)
    th = rng.uniform(0, 2 * np.pi, 64)
    w = 0.8 * np.column_stack([np.cos(th), -np.sin(th)])
    mu = np.tile([0.9, a], (64, 1))
    x1, z, u1 = closed_form(w, 0.9, a)
    orbit = solve_orbit(g, radius=0.8, mu={"Omega": 0.9, "a": a})
    assert orbit.config["mu"] == {"Omega": 0.9, "a": a}  # the Solution records its member
    ss = steady_state(orbit, w, mu)
    for got, want in ((ss["x1"], x1), (ss["z"], z), (ss["u1"], u1)):
        assert np.abs(got - want).max() < 1e-10
    series = solve_taylor(g, order=13, radius=0.8, mu={"Omega": 0.9, "a": a})  # sin: not polynomial
    st = steady_state(series, w * 0.5, mu)
    x1, z, u1 = closed_form(w * 0.5, 0.9, a)
    assert np.abs(st["u1"] - u1).max() < 1e-10 and np.abs(st["z"] - z).max() < 1e-12
    assert not steady_state(series, w * 0.5, mu * [1, 1.01])["valid"].any()  # another member: not valid


def test_a_family_range_must_hold_a_plant_parameter_and_its_nominal_value(tmp_path):
    for k, (bad, needle) in enumerate(
        (
            ("family = {a: (1.5, 2.0)}", "the nominal value 1 (params) is outside the range (1.5, 2.0)"),
            ("family = {Omega: (0.5, 2.0)}", "Omega is not a plant parameter"),
            ("family = {a: (1.0, 1.0)}", "is one value"),
        )
    ):
        with pytest.raises(ModelError, match=r"family\[.*" + needle.replace("(", r"\(").replace(")", r"\)")):
            (tmp_path / str(k)).mkdir()
            _derived(tmp_path / str(k), "bad", FAMILY.replace("family = {a: (0.5, 2.0)}", bad))


def test_simulate_at_a_member_stays_on_the_manifold_and_a_mismatch_is_reported(family, tmp_path):
    """`regsym simulate` of an orbit Solution at a = 1.6 with `--set a=1.6`: the run stays on the
    manifold; `--plant-set a=1.2` runs the plant at another member: an error the summary reports
    as the mismatch's; a name that is not a family parameter is refused."""
    path, g = family
    env = dict(os.environ)

    def regsym(*args):
        cmd = [sys.executable, "-m", "regsym", *map(str, args)]
        return subprocess.run(cmd, capture_output=True, text=True, env=env)

    run = regsym(
        "baseline",
        path,
        "--method",
        "orbit",
        "--radius",
        "0.8",
        "--set",
        "Omega=0.9",
        "--set",
        "a=1.6",
        "--out",
        tmp_path / "orbit",
    )
    assert run.returncode == 0, run.stderr
    sim = ["simulate", tmp_path / "orbit", "--set", "w1=0.8", "--set", "Omega=0.9", "--set", "a=1.6", "--T", "20"]
    run = regsym(*sim, "--json", "--out", tmp_path / "on")
    assert run.returncode == 0, run.stderr
    on = json.loads(run.stdout)
    assert on["mu"] == [0.9, 1.6] and on["mean_abs_error"]["e1"] < 1e-6 and "mismatch" not in on
    run = regsym(*sim, "--plant-set", "a=1.2", "--json", "--out", tmp_path / "off")
    assert run.returncode == 0, run.stderr
    off = json.loads(run.stdout)
    assert off["plant_mu"] == [0.9, 1.2] and off["mismatch"] == {"a": pytest.approx(-0.4)}
    assert off["mean_abs_error"]["e1"] > 100 * on["mean_abs_error"]["e1"]
    run = regsym(*sim, "--plant-set", "Omega=1.0", "--out", tmp_path / "bad")
    assert run.returncode == 2 and "--plant-set: Omega: not a family parameter of family_toy" in run.stderr
    assert not (tmp_path / "bad").exists()
    # the nominal member where --set leaves the parameter out: the orbit at a = 1.6 is not valid there
    run = regsym("simulate", tmp_path / "orbit", "--set", "w1=0.8", "--set", "Omega=0.9", "--out", tmp_path / "nom")
    assert run.returncode == 2 and "a = 1 is not the Solution's a = 1.6" in run.stderr, run.stderr


def test_a_grid_over_the_family_and_its_report(family, tmp_path):
    """`regsym grid` of a series at one member: by default its amplitudes (12 cells) at its member,
    all valid and on the manifold; a config's [axes] over the family parameter leaves the other
    members out (not valid: the series is at a = 1), and the report draws it."""
    path, g = family
    env = dict(os.environ)

    def regsym(*args):
        cmd = [sys.executable, "-m", "regsym", *map(str, args)]
        return subprocess.run(cmd, capture_output=True, text=True, env=env)

    solve_taylor(g, order=13, radius=0.8, mu={"Omega": 0.9}).save(tmp_path / "series")
    cfg = tmp_path / "g.toml"
    cfg.write_text("[sim]\nT = 5.0\n")
    run = regsym("grid", tmp_path / "series", "--config", cfg, "--out", tmp_path / "grid")
    assert run.returncode == 0, run.stderr
    s = json.loads(run.stdout.strip().splitlines()[-1])
    assert s["cells"] == 12 and s["axes"] == ["w1"] and s["simulated_ok"] == 12 and s["median"] < 1e-9
    cells = json.loads((tmp_path / "grid" / "cells.json").read_text())
    assert {c["a"] for c in cells} == {1.0} and {c["Omega"] for c in cells} == {0.9}
    cfg.write_text("[axes]\na = {start = 0.6, stop = 1.4, step = 0.4}\nw1 = 0.5\n[sim]\nT = 5.0\n")
    run = regsym("grid", tmp_path / "series", "--config", cfg, "--out", tmp_path / "grid2")
    assert run.returncode == 0, run.stderr
    s = json.loads(run.stdout.strip().splitlines()[-1])
    assert s["cells"] == 3 and s["axes"] == ["a"] and s["not_simulated_invalid"] == 2
    cells = json.loads((tmp_path / "grid2" / "cells.json").read_text())
    assert [c["valid"] for c in cells] == [False, True, False] and "a = 0.6" in cells[0]["reason"]
    run = regsym("report", tmp_path / "grid2")
    assert run.returncode == 0, run.stderr
    assert (
        "Grid: 3 cells (a; w1 = 0.5, w2 = 0, Omega = 0.9)" in (tmp_path / "grid2" / "report" / "report.md").read_text()
    )


def test_the_helicopter_family_at_its_nominal_mass_is_the_helicopter():
    """models/helicopter_family.py (the mass 4 to 6 kg, the inertias scaled with it) at m = 4.9 kg
    is models/helicopter.py: orbit collocation of both on the same orbit agrees to 1e-11 in every
    state and input; at the range's ends the hover thrust is m g over the rotor's tilt, as a
    heavier body needs."""
    from regsym.solution.steady import trim
    from regsym.symbolic.generated import load_generated

    hf, h = load_generated("helicopter_family"), load_generated("helicopter")
    assert hf.family == {"m": 4.9} and hf.meta["exo_params"] == ["Omega", "m"]
    th = np.linspace(0, 2 * np.pi, 40, endpoint=False) + 0.1
    w = 2.25 * np.column_stack([np.cos(th), -np.sin(th)])
    a = steady_state(solve_orbit(hf, radius=2.25, mu={"Omega": 0.75, "m": 4.9}), w, np.tile([0.75, 4.9], (40, 1)))
    b = steady_state(solve_orbit(h, radius=2.25, mu={"Omega": 0.75}), w, np.tile([0.75], (40, 1)))
    assert max(np.abs(a[k] - b[k]).max() for k in h.meta["states"] + h.meta["inputs"]) < 1e-11
    nominal = trim(h, {"Omega": 0.75})
    for m in (4.0, 6.0):
        t = trim(hf, {"Omega": 0.75, "m": m})
        assert abs(t["u_TM"] / m - nominal["u_TM"] / 4.9) < 1e-3 * nominal["u_TM"] / 4.9


def test_a_grid_with_a_mismatch_runs_the_plant_at_the_other_member(family, tmp_path):
    """[mismatch] a = offsets: each cell's regulator (here each cell's exact orbit collocation at
    a) drives the plant at a + offset. Against the closed loop written here from the model's
    formulas and the closed form (x1' = a' (c + K (x - pi)) + sin x1, z' = -a' z + x1), integrated
    by SciPy: every cell's mean |e|; on the manifold at offset 0, off it elsewhere. The report's
    robustness map holds one row per offset; a [mismatch] name that is not a family parameter,
    is refused."""
    from scipy.integrate import solve_ivp

    from regsym.closed_loop.grid.config import load_grid_config
    from regsym.closed_loop.grid.run import default_axes, run_grid
    from regsym.closed_loop.report import plant_members, robustness_table, traces_at
    from regsym.closed_loop.simulate import lqr_gain
    from regsym.errors import InputError

    _, g = family
    toml = tmp_path / "mis.toml"
    axes = "[axes]\nw1 = 0.8\nOmega = 1.1\na = 1.2\n"
    toml.write_text(axes + "[mismatch]\na = {start = -0.3, stop = 0.3, step = 0.3}\n[sim]\nT = 6.0\n")
    cfg = load_grid_config(toml, axes=default_axes(g), family=list(g.family))
    out = run_grid(g, None, cfg, reference="orbit")
    cells = out["cells"]
    assert [c["mismatch_a"] for c in cells] == [-0.3, 0.0, 0.3] and out["summary"]["mismatch"] == ["mismatch_a"]
    K = lqr_gain(g, q=cfg.lqr.q, r=cfg.lqr.r).K[0]
    a, om = 1.2, 1.1
    t = np.linspace(0.0, 6.0, 601)
    means = []
    for cell in cells:
        ap = a + cell["mismatch_a"]

        def rhs(_, y, ap=ap):
            x1, z, w1, w2 = y
            px, pz, c = closed_form(np.array([[w1, w2]]), om, a)
            u = c[0] + K @ np.array([x1 - px[0], z - pz[0]])
            return [ap * u + np.sin(x1), -ap * z + x1, om * w2, -om * w1]

        px, pz, _ = closed_form(np.array([[0.8, 0.0]]), om, a)
        y = solve_ivp(rhs, (0, 6.0), [px[0], pz[0], 0.8, 0.0], t_eval=t, rtol=1e-11, atol=1e-13).y
        e = np.abs(y[0] - y[2])
        mean = float(np.sum((e[1:] + e[:-1]) / 2) / (len(t) - 1))  # the trapezoidal mean over [0, T]
        means.append(mean)
        if cell["mismatch_a"] == 0.0:
            assert cell["mean_abs_e1"] < 1e-10 and mean < 1e-9
        else:
            assert mean > 1e-3 and abs(cell["mean_abs_e1"] - mean) < 1e-6 * mean, (cell, mean)
    rob = robustness_table(out)
    assert rob is not None and rob["offsets"] == [-0.3, 0.0, 0.3] and rob["cells"] == [1, 1, 1]
    # the report's traces run the loop each cell ran: the plant at the cell's member plus its offset
    mu = np.array([[c["Omega"], c["a"]] for c in cells])
    plant = plant_members(cells, ["Omega", "a"], mu)
    assert plant is not None and np.allclose(plant[:, 1], [0.9, 1.2, 1.5]) and np.all(plant[:, 0] == 1.1)
    assert plant_members([{"Omega": 1.1, "a": 1.2}], ["Omega", "a"], mu[:1]) is None  # no [mismatch]
    orbit = solve_orbit(g, radius=0.8, mu={"Omega": om, "a": a})
    tr = traces_at(orbit, np.tile([0.8, 0.0], (3, 1)), mu, cfg.sim, cfg.lqr, cfg.stabilizer, plant_mu=plant)
    ez = np.abs(np.column_stack([np.zeros(3), tr["ez"]]))  # e1 from t = dt; at t = 0 on the manifold (e1 = 0)
    for k, mean in enumerate(means):
        traced = float(np.sum((ez[k, 1:] + ez[k, :-1]) / 2) / (ez.shape[1] - 1))
        assert abs(traced - mean) < 1e-6 * max(mean, 1e-3), (k, traced, mean)
    # through the CLI: the report's headline row says it pools the offsets; the robustness map drawn
    orbit.save(tmp_path / "orbit")
    cli = [sys.executable, "-m", "regsym"]
    run = subprocess.run(
        cli + ["grid", tmp_path / "orbit", "--config", toml, "--out", tmp_path / "g"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    run = subprocess.run(cli + ["report", tmp_path / "g"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    md = (tmp_path / "g" / "report" / "report.md").read_text()
    assert "| orbit, every mismatch pooled |" in md and (tmp_path / "g" / "report" / "robustness.png").is_file()
    toml.write_text("[mismatch]\nOmega = 0.1\n")
    with pytest.raises(InputError, match="mismatch.Omega"):
        load_grid_config(toml, axes=default_axes(g), family=list(g.family))
    from regsym.closed_loop.grid.config import resolve_time

    toml.write_text("[mismatch]\na = 0.1\n[estimator]\nomega0 = 1.0\n")  # Omega estimated: no mismatch with it
    cfg = load_grid_config(toml, axes=default_axes(g), family=list(g.family))
    with pytest.raises(InputError, match="mis.toml: mismatch.a: .*estimator"):
        resolve_time(cfg, g, toml)
