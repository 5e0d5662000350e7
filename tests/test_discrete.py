"""Discrete time (a model's ``time = "discrete"``): x+ = f(x, u, w), w+ = s(w, mu), the regulator
equations pi(s(w)) = f(pi(w), c(w), w), 0 = h(pi(w), w), through the trim, orbit and disc
collocation, the Taylor series, the PINN and a closed loop stepped sample by sample.

Referees, none of them regsym code:

* models/pendulum_sampled.py (the pendulum's explicit Euler step, the tone sampled exactly): the
  steady state in closed form (the model's docstring);
* a plant whose stable zero dynamics is driven by x1^2, z+ = a z + x1^2: pi_z = w^T P w with P
  from the Stein equation R^T P R - a P = E11 (R the step's rotation), solved here by NumPy on the
  Kronecker form.
"""

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch
from test_torus import _derived

from regsym.closed_loop.discrete import simulate_discrete
from regsym.closed_loop.simulate import lqr_gain
from regsym.errors import InputError, ModelError
from regsym.paths import MODELS_DIR
from regsym.solution.baseline.disc import solve_disc
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.protocol import residual, steady_state
from regsym.solution.steady import orbit_w, trim
from regsym.symbolic.model import load_model

G, L, M, B, H = 9.81, 0.5, 1.2, 0.3, 0.05
SAMPLED = (MODELS_DIR / "pendulum_sampled.py").read_text()


def rotation(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, s], [-s, c]])


def sampled_closed_form(w, om):
    """The sampled pendulum's steady state by name at points w [N, 2] (om a number or [N])."""
    a = np.asarray(om, dtype=float) * H
    c, s = np.cos(a), np.sin(a)

    def ahead(v):
        return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]])

    def p_omega(v):
        return (ahead(v)[:, 0] - v[:, 0]) / H

    u = M * L**2 * ((p_omega(ahead(w)) - p_omega(w)) / H + (G / L) * np.sin(w[:, 0])) + B * p_omega(w)
    return {"theta": w[:, 0], "omega": p_omega(w), "u_tau": u}


def worst(sol, w, om, ref) -> float:
    ss = steady_state(sol, w, np.full((len(w), 1), om))
    return max(float(np.max(np.abs(ss[k] - v) / np.maximum(1.0, np.abs(v)))) for k, v in ref.items())


@pytest.fixture(scope="module")
def sampled():
    from regsym.symbolic.generated import load_generated

    return load_generated("pendulum_sampled")


def test_the_sampled_pendulum_through_every_solver_is_its_closed_form(sampled):
    assert sampled.discrete and sampled.meta["formulations"]["general"]["rows"][0] == "next_theta"
    om, r = 1.1, 1.2
    w = orbit_w(r, 2 * np.pi * np.arange(37) / 37 + 0.2)
    orbit = solve_orbit(sampled, radius=r, mu={"Omega": om})
    assert worst(orbit, w, om, sampled_closed_form(w, om)) < 1e-10
    rng = np.random.default_rng(0)
    r_, a_ = 0.95 * np.sqrt(rng.uniform(size=200)), rng.uniform(0, 2 * np.pi, 200)
    wd = np.column_stack([r_ * np.cos(a_), r_ * np.sin(a_)])  # inside the disc of radius 1
    series = solve_taylor(sampled, order=15, radius=1.2, mu={"Omega": om}, warn=False)
    assert worst(series, wd, om, sampled_closed_form(wd, om)) < 1e-10
    disc = solve_disc(sampled, radius=1.0, mu={"Omega": om})
    assert disc.valid(wd, np.full((len(wd), 1), om)).all()
    assert worst(disc, wd, om, sampled_closed_form(wd, om)) < 1e-10
    # the Solutions' own residual of pi(s(w)) = f(pi, c, w): the step ahead is the rotated point
    mus = np.full((len(wd), 1), om)
    assert float(np.max(np.abs(residual(disc, wd, mus)))) < 1e-9
    assert float(np.max(np.abs(residual(series, wd, mus)))) < 1e-9
    t = trim(sampled, {"Omega": om})
    assert max(abs(t[k]) for k in ("theta", "omega", "u_tau")) < 1e-14


STEIN = '''
"""x1+ = 0.5 x1 + u, z+ = a z + x1^2 (stable zero dynamics driven by x1^2), e = x1 - w1."""
import sympy as sp
x1, z, u1 = sp.symbols("x1 z u1", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Om = sp.Symbol("Om", positive=True)
a = sp.Symbol("a", positive=True)
time = "discrete"
states = [x1, z]
inputs = [u1]
exo_states = [w1, w2]
exo_params = {Om: (0.2, 0.9)}
params = {a: 0.6}
f = [0.5 * x1 + u1, a * z + x1**2]
h = [x1 - w1]
s = [sp.cos(Om) * w1 + sp.sin(Om) * w2, -sp.sin(Om) * w1 + sp.cos(Om) * w2]
'''


def test_a_quadratic_steady_state_from_the_stein_equation(tmp_path):
    _, g = _derived(tmp_path, "stein_plant", STEIN)
    om, r = 0.7, 1.3
    R = rotation(om)
    E11 = np.array([[1.0, 0.0], [0.0, 0.0]])
    P = np.linalg.solve(np.kron(R.T, R.T) - 0.6 * np.eye(4), E11.ravel(order="F")).reshape(2, 2, order="F")
    assert np.allclose(R.T @ P @ R - 0.6 * P, E11)
    w = orbit_w(r, 2 * np.pi * np.arange(29) / 29 + 0.3)
    ref = {"x1": w[:, 0], "z": np.einsum("ni,ij,nj->n", w, P, w), "u1": (w @ R.T)[:, 0] - 0.5 * w[:, 0]}
    assert np.ptp(ref["z"]) > 0.1  # the quadratic form is not constant on the orbit
    assert worst(solve_orbit(g, radius=r, mu={"Om": om}), w, om, ref) < 1e-10
    assert worst(solve_taylor(g, order=4, radius=r, mu={"Om": om}, warn=False), w, om, ref) < 1e-10


def test_the_pinn_learns_the_stein_quadratic_form_and_states_its_error(tmp_path):
    """A short random-features training of the Stein plant (3 s here; 300 features, 1500 points)
    against its quadratic form, P solved per Om from R^T P R - a P = E11, at random points of its
    disc and Om range: every state and input, and honest where it calls a point valid. (Its default
    training: 29 s, 2000 points median 2.5e-7, max 9.7e-6, all within 1e-4 and valid.)"""
    from seeded import seeded_train, short_features_config

    _, g = _derived(tmp_path, "stein_plant", STEIN)
    cfg = short_features_config()
    sol = seeded_train(g, cfg)
    rng = np.random.default_rng(5)
    n = 400
    radius = sol.region().radius
    r, th = radius * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, n)
    w = np.column_stack([r * np.cos(th), r * np.sin(th)])
    om = rng.uniform(0.2, 0.9, n)
    E11 = np.array([[1.0, 0.0], [0.0, 0.0]]).ravel(order="F")
    z, u = np.empty(n), np.empty(n)
    for k in range(n):
        R = rotation(om[k])
        P = np.linalg.solve(np.kron(R.T, R.T) - 0.6 * np.eye(4), E11).reshape(2, 2, order="F")
        z[k], u[k] = w[k] @ P @ w[k], (R @ w[k])[0] - 0.5 * w[k, 0]
    ss = steady_state(sol, w, om[:, None])
    ref = {"x1": w[:, 0], "z": z, "u1": u}
    true = np.max([np.abs(ss[k] - v) / np.maximum(1.0, np.abs(v)) for k, v in ref.items()], axis=0)
    assert np.median(true) < 5e-4 and true.max() < 5e-3, (np.median(true), true.max())  # 1.2e-4, 8e-4 here
    valid = sol.valid(w, om[:, None])
    assert valid.mean() > 0.5 and np.all(true[valid] <= sol.tol)


def test_the_closed_loop_stays_on_the_manifold_and_returns_to_it(sampled):
    om = 1.0
    sol = solve_taylor(sampled, order=15, radius=1.2, mu={"Omega": om}, warn=False)
    lqr = lqr_gain(sampled)
    assert np.max(np.abs(lqr.closed_loop_eigenvalues)) < 1  # the discrete-time LQR: inside the unit circle
    on = simulate_discrete(sol, lqr.K, [1.0, 0.0], [om], steps=600)
    assert not on.diverged[0] and on.mean_abs_error[0, 0] < 1e-12
    off = simulate_discrete(sol, lqr.K, [1.0, 0.0], [om], steps=600, x_offset=[0.1, 0.0])
    e = np.abs(off.traces["e"][0, :, 0])
    assert e[0] > 0.05 and e[-50:].max() < 1e-6  # regulated back onto the steady state
    # w+ = s(w): the samples turn by Omega h per step
    assert np.allclose(off.traces["w1"][0, :3], np.cos(np.arange(3) * om * H))


def test_discrete_time_models_that_are_not_supported_are_refused_by_name(tmp_path, sampled):
    cases = {
        "not_rotation": (
            SAMPLED.replace("sp.cos(Omega * h_s) * w1 + sp.sin", "1.1 * sp.cos(Omega * h_s) * w1 + sp.sin"),
            "s",
        ),
        "bad_time": (SAMPLED.replace('time = "discrete"', 'time = "sampled"'), "time"),
        "two_inputs": (
            SAMPLED.replace("inputs = [u]", "u2 = sp.Symbol('u2', real=True)\ninputs = [u, u2]").replace(
                "+ u / (M * l**2))", "+ (u + u2) / (M * l**2))"
            ),
            "time",
        ),
    }
    for name, (text, item) in cases.items():
        path = tmp_path / f"{name}.py"
        path.write_text(text)
        with pytest.raises(ModelError) as exc:
            load_model(path)
        assert exc.value.item == item, (name, exc.value)
    from regsym.solution.baseline.torus import solve_torus

    with pytest.raises(InputError, match="continuous time so far"):
        solve_torus(sampled, radii=[1.0], mu={"Omega": 1.0})
    # the RK4 closed loop refuses it (the grid steps its map instead: below)
    from regsym.closed_loop.simulate import simulate

    with pytest.raises(InputError, match="continuous time so far"):
        simulate(sampled, lambda w, mu: (w, w[:, :1]), np.zeros((1, 2)), [[1.0, 0.0]], [[1.0]], T=0.1)
    # a file that imports the time module is a continuous-time model
    path = tmp_path / "with_import.py"
    path.write_text(
        "import time\n"
        + SAMPLED.replace('time = "discrete"\n', "").replace(
            SAMPLED[SAMPLED.index("s = [sp.cos") :].splitlines()[0],
            "s = [Omega * w2, -Omega * w1]",
        )
    )
    assert load_model(path).time == "continuous"
    # ... and one that imports it inside a helper still declares its own time
    path = tmp_path / "helper_import.py"
    path.write_text(SAMPLED + "\n\ndef _stamp():\n    import time\n\n    return time.time()\n")
    assert load_model(path).time == "discrete"


def test_cli_simulate_steps_a_discrete_model(tmp_path):
    env = dict(os.environ)

    def regsym(*args):
        return subprocess.run(
            [sys.executable, "-m", "regsym", *map(str, args)], capture_output=True, text=True, env=env
        )

    out = tmp_path / "orbit"
    p = regsym("baseline", "pendulum_sampled", "--method", "orbit", "--radius", "1", "--set", "Omega=1", "--out", out)
    assert p.returncode == 0, p.stderr
    sim = ["simulate", out, "--set", "w1=1", "--set", "Omega=1"]
    p = regsym(*sim, "--steps", "200", "--json", "--out", tmp_path / "sim")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["time"] == "discrete" and s["steps"] == 200 and s["mean_abs_error"]["e1"] < 1e-12
    lines = (tmp_path / "sim" / "trace.csv").read_text().splitlines()
    assert lines[0] == "k,w1,e1,u_tau" and len(lines) == 202
    p = regsym(*sim, "--T", "10", "--out", tmp_path / "bad")
    assert p.returncode == 2 and "--steps" in p.stderr and not (tmp_path / "bad").exists()
    # the grid steps the map: its config says how many samples, the report draws them
    p = regsym("grid", out, "--out", tmp_path / "grid")
    assert p.returncode == 0, p.stderr
    cfg = json.loads((tmp_path / "grid" / "config.json").read_text())["grid"]
    assert cfg["sim"]["steps"] == 600
    summary = json.loads((tmp_path / "grid" / "summary.json").read_text())
    assert summary["time"] == "discrete" and summary["simulated_ok"] == 1 and summary["median"] < 1e-12
    p = regsym("report", tmp_path / "grid")
    assert p.returncode == 0, p.stderr
    assert "600 samples per run" in (tmp_path / "grid" / "report" / "report.md").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text("[sim]\nT = 10.0\n")
    p = regsym("grid", out, "--config", bad, "--out", tmp_path / "bad_grid")
    assert p.returncode == 2 and "bad.toml" in p.stderr and "sim.T" in p.stderr
    assert not (tmp_path / "bad_grid").exists()


def test_the_grid_steps_each_cell_by_the_plants_map(sampled):
    """run_grid of a discrete-time model against a loop written here from the model's formulas
    (the Euler step, the rotation, the law u = c + K (x - pi)): every cell's mean and max |e|; a
    cell past its state bound stops at the step it left it; the exact reference per cell stays on
    the manifold; what a discrete grid cannot take is refused by name."""
    from regsym.closed_loop.grid.config import Estimator, GridConfig, OmegaAxis, Sim, Stabilizer, W1Axis
    from regsym.closed_loop.grid.run import run_grid
    from regsym.errors import OptionError
    from regsym.symbolic.generated import load_generated

    om, steps = 1.0, 300
    sol = solve_taylor(sampled, order=3, radius=1.5, mu={"Omega": om}, warn=False)  # a few 1e-4 off
    K = lqr_gain(sampled).K
    cfg = GridConfig(w1=W1Axis(0.5, 1.5, 0.5), Omega=OmegaAxis(om, om, 1.0), sim=Sim(steps=steps))
    cells = run_grid(sampled, sol, cfg)["cells"]
    R = rotation(om * H)
    for cell in cells:
        w = np.array([cell["w1"], 0.0])
        ss = steady_state(sol, w[None], [[om]])
        x = np.array([ss["theta"][0], ss["omega"][0]])
        e = []
        for _ in range(steps + 1):
            ss = steady_state(sol, w[None], [[om]])
            u = ss["u_tau"][0] + K[0] @ (x - np.array([ss["theta"][0], ss["omega"][0]]))
            e.append(abs(x[0] - w[0]))
            th, dth = x
            x = np.array([th + H * dth, dth + H * (-(G / L) * np.sin(th) - B / (M * L**2) * dth + u / (M * L**2))])
            w = R @ w
        assert np.isclose(cell["mean_abs_e1"], np.mean(e), rtol=1e-9, atol=0), cell
        assert np.isclose(cell["max_abs_e1"], np.max(e), rtol=1e-9, atol=0), cell
        assert cell["t_end"] == steps and not cell["diverged"]
    assert max(c["mean_abs_e1"] for c in cells) > 1e-6  # a Solution that is off: the loop sees it
    # a state bound between the cells' amplitudes: the large one stops at its first sample
    bounded = replace(cfg, sim=Sim(steps=steps, state_bound=1.2))
    by_w1 = {c["w1"]: c for c in run_grid(sampled, sol, bounded)["cells"]}
    assert by_w1[1.5]["diverged"] and by_w1[1.5]["t_end"] == 0 and "beyond 1.2" in by_w1[1.5]["reason"]
    assert by_w1[1.5]["mean_abs_e1"] is None and not by_w1[0.5]["diverged"]
    # each cell's own orbit collocation: on the manifold to round-off
    ref = replace(cfg, Omega=OmegaAxis(0.5, 1.5, 0.5))
    out = run_grid(sampled, None, ref, reference="orbit")
    assert out["summary"]["simulated_ok"] == 9 and out["summary"]["max"] < 1e-12
    for refused, err in (
        (replace(cfg, sim=Sim(T=10.0)), "sim.T"),
        (replace(cfg, stabilizer=Stabilizer(kind="paper")), "stabilizer"),
        (replace(cfg, estimator=Estimator(enabled=True)), "continuous time so far"),
    ):
        with pytest.raises((InputError, OptionError), match=err):
            run_grid(sampled, sol, refused)
    with pytest.raises(InputError, match="sim.steps"):  # samples are a discrete-time model's
        run_grid(load_generated("pendulum"), None, GridConfig(sim=Sim(steps=10)), reference="orbit")


def test_the_pinn_learns_the_sampled_steady_state_and_states_its_error(sampled):
    """A short random-features training (5 s here): the network at s(w) where continuous time has
    its Lie derivative; against the closed form at random points, and honest where it is valid."""
    from seeded import seeded_train, short_features_config

    cfg = short_features_config()
    sol = seeded_train(sampled, cfg)
    rng = np.random.default_rng(3)
    n = 1000
    r, a = 1.5 * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, n)
    w = np.column_stack([r * np.cos(a), r * np.sin(a)])
    om = rng.uniform(0.25, 1.5, n)
    ss = steady_state(sol, w, om[:, None])
    ref = sampled_closed_form(w, om)
    true = np.max([np.abs(ss[k] - v) / np.maximum(1.0, np.abs(v)) for k, v in ref.items()], axis=0)
    assert np.median(true) < 1e-3 and true.max() < 1e-2
    valid = sol.valid(w, om[:, None])
    assert valid.mean() > 0.5 and np.all(true[valid] <= sol.tol)
    assert np.all(sol.error_estimate(w, om[:, None])[valid] >= true[valid])
    # the continuous-time jet would be another function: the network's d1 is sigma one step ahead
    _, d1, _ = sol.tensor_jet(torch.as_tensor(w[:5]), torch.as_tensor(om[:5, None]))
    ahead = np.column_stack([np.cos(om[:5] * H) * w[:5, 0] + np.sin(om[:5] * H) * w[:5, 1]])
    assert np.allclose(d1.numpy()[:, 0], ahead[:, 0], atol=1e-2)


def test_a_batch_of_runs_stops_each_at_its_own_step_and_a_non_finite_error_is_divergence(sampled, monkeypatch):
    """Two runs at once, one of which leaves its state bound mid-run (omega = Omega w2 grows to
    1.35 > 1.2 while theta stays at 0.9): each run's stop step, mean and max |e| against a loop
    written here from the model's formulas; then an error that turns NaN at one sample stops
    that run there ("error non-finite"), never a finite mean."""
    om, steps, bound = 1.5, 120, 1.2
    sol = solve_taylor(sampled, order=6, radius=1.0, mu={"Omega": om}, warn=False)
    K = lqr_gain(sampled).K
    w0 = np.array([[0.9, 0.0], [0.5, 0.0]])
    res = simulate_discrete(sol, K, w0, [[om], [om]], steps=steps, state_bound=bound)
    R = rotation(om * H)
    for b in range(2):
        w = w0[b].copy()
        ss = steady_state(sol, w[None], [[om]])
        x = np.array([ss["theta"][0], ss["omega"][0]])
        e, stop = [], steps
        for k in range(steps + 1):
            if np.max(np.abs(x)) > bound:
                stop = k
                break
            ss = steady_state(sol, w[None], [[om]])
            u = ss["u_tau"][0] + K[0] @ (x - np.array([ss["theta"][0], ss["omega"][0]]))
            e.append(abs(x[0] - w[0]))
            th, dth = x
            x = np.array([th + H * dth, dth + H * (-(G / L) * np.sin(th) - B / (M * L**2) * dth + u / (M * L**2))])
            w = R @ w
        assert res.t_end[b] == stop and res.diverged[b] == (stop < steps)
        assert np.isclose(res.max_abs_error[b, 0], max(e), rtol=1e-9, atol=0)
        if stop == steps:
            assert np.isclose(res.mean_abs_error[b, 0], np.mean(e), rtol=1e-9, atol=0)
    assert 0 < res.t_end[0] < steps and res.t_end[1] == steps  # the first stops mid-run, the second runs on
    assert np.isnan(res.traces["e"][0, int(res.t_end[0]) :]).all() and np.isfinite(res.traces["e"][1]).all()
    # an output that is NaN at one sample (a finite state): that run stops there
    output, calls = sampled.torch.output, {"n": 0}

    def flaky(x, w, m):
        calls["n"] += 1
        e = output(x, w, m)
        return e * np.nan if calls["n"] == 6 else e

    monkeypatch.setattr(sampled.torch, "output", flaky)
    res = simulate_discrete(sol, K, [0.5, 0.0], [om], steps=20)
    assert res.diverged[0] and res.t_end[0] == 5 and res.reason[0] == "error non-finite"
    assert np.isnan(res.mean_abs_error[0, 0])
