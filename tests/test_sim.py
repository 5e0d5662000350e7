"""Closed loop: exact feedforward tracks to RK4 level, a wrong one does not; batching;
LQR stability; divergence detection; the grid command on a small grid."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from regsym.closed_loop.simulate import lqr_gain, simulate, solution_feedforward
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.protocol import Region, Solution

P = {"g": 9.81, "l": 0.5, "M": 1.2, "b": 0.3}


class PendulumClosedForm(Solution):
    """The pendulum's exact steady state (independent of every solver)."""

    kind = "closed-form"
    scale_u = 1.0

    def tensor_jet(self, w, mu):
        w1, w2, om = w[:, 0], w[:, 1], mu[:, 0]
        ml2 = P["M"] * P["l"] ** 2
        u = self.scale_u * (ml2 * (-(om**2) * w1 + P["g"] / P["l"] * torch.sin(w1)) + P["b"] * om * w2)
        sig = torch.stack([w1, om * w2, u], dim=1)
        d1 = torch.stack([om * w2, -(om**2) * w1, torch.zeros_like(u)], dim=1)
        d2 = torch.stack([-(om**2) * w1, -(om**3) * w2, torch.zeros_like(u)], dim=1)
        return sig, d1, d2

    def valid(self, w, mu):
        return np.ones(len(w), dtype=bool)

    def region(self):  # any w, the Omega range the model declares
        lo, hi = self.gen.meta["exo_param_ranges"]["Omega"]
        return Region(None, False, np.array([float(lo)]), np.array([float(hi)]))


@pytest.mark.slow
def test_exact_feedforward_tracks_at_rk4_level_and_wrong_one_does_not(gen):
    g = gen("pendulum")
    L = lqr_gain(g)
    exact = PendulumClosedForm(gen=g, formulation="general", arrays={})
    r = simulate(g, solution_feedforward(exact), L.K, [[1.2, 0.0]], [[0.8]], T=30, dt=0.01)
    assert not r.diverged[0] and r.max_abs_error[0, 0] < 1e-8
    wrong = PendulumClosedForm(gen=g, formulation="general", arrays={})
    wrong.scale_u = 1.01
    r2 = simulate(g, solution_feedforward(wrong), L.K, [[1.2, 0.0]], [[0.8]], T=30, dt=0.01)
    assert r2.mean_abs_error[0, 0] > 1e3 * max(r.mean_abs_error[0, 0], 1e-12)


@pytest.mark.slow
def test_batched_integration_equals_one_at_a_time(gen):
    g = gen("helicopter")
    orb = solve_orbit(g, radius=2.0, mu={"Omega": 0.75})
    L = lqr_gain(g)
    ff = solution_feedforward(orb)
    phases = np.array([0.0, 1.0, 2.5])
    w0 = np.column_stack([2 * np.cos(phases), -2 * np.sin(phases)])
    mu = np.full((3, 1), 0.75)
    off = np.zeros((3, 12))
    off[:, 2] = [0.1, -0.05, 0.02]  # off the manifold in altitude
    batch = simulate(g, ff, L.K, w0, mu, T=3, x_offset=off)
    for i in range(3):
        one = simulate(g, ff, L.K, w0[i : i + 1], mu[i : i + 1], T=3, x_offset=off[i : i + 1])
        for a, b in ((one.mean_abs_error[0], batch.mean_abs_error[i]), (one.max_abs_error[0], batch.max_abs_error[i])):
            assert np.all(np.abs(a - b) <= 1e-12 * (1 + np.abs(b)))


def test_lqr_closes_a_stable_loop_on_the_helicopter_linearization(gen):
    L = lqr_gain(gen("helicopter"))
    assert np.real(L.closed_loop_eigenvalues).max() < 0
    # and the open loop is not asymptotically stable (double integrators, undamped zero dynamics)
    assert np.linalg.eigvals(L.A).real.max() >= -1e-9


@pytest.mark.slow
def test_divergence_is_detected_and_does_not_poison_the_batch(gen):
    g = gen("helicopter")
    orb = solve_orbit(g, radius=2.0, mu={"Omega": 0.75})
    L = lqr_gain(g)
    ff_good = solution_feedforward(orb)

    def ff(w, mu):  # the second trajectory gets a feedforward with a thrust bias
        pi, c = ff_good(w, mu)
        c = c.clone()
        c[1:, 0] += 30.0
        return pi, c

    r = simulate(g, ff, L.K, [[2.0, 0.0], [2.0, 0.0]], [[0.75], [0.75]], T=30, state_bound=50.0)
    assert not r.diverged[0] and r.diverged[1]
    assert 0 < r.t_end[1] < 30 and r.reason[1]
    alone = simulate(g, ff_good, L.K, [[2.0, 0.0]], [[0.75]], T=30)
    assert np.abs(alone.mean_abs_error[0] - r.mean_abs_error[0]).max() < 1e-12
    assert np.isnan(r.mean_abs_error[1]).all()


@pytest.mark.slow
def test_grid_and_simulate_cli_on_a_small_grid(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "regsym", *a], capture_output=True, text=True)  # noqa: E731
    r = run(
        "baseline",
        "helicopter",
        "--method",
        "orbit",
        "--radius",
        "1",
        "--set",
        "Omega=0.5",
        "--out",
        str(tmp_path / "orb"),
    )
    assert r.returncode == 0, r.stderr
    cfg = tmp_path / "grid.toml"
    cfg.write_text(
        "[w1]\nstart = 1.0\nstop = 1.0\nstep = 1.0\n[Omega]\nstart = 0.5\nstop = 0.5\nstep = 0.5\n[sim]\nT = 5.0\n"
    )
    r = run("grid", str(tmp_path / "orb"), "--config", str(cfg), "--out", str(tmp_path / "grid"))
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "grid" / "summary.json").read_text())
    assert summary["cells"] == 1 and summary["feasible"] == 1 and summary["median"] < 1e-10
    r = run(
        "simulate",
        str(tmp_path / "orb"),
        "--set",
        "w1=1",
        "--set",
        "Omega=0.5",
        "--T",
        "5",
        "--json",
        "--out",
        str(tmp_path / "sim"),
    )
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert not s["diverged"] and s["max_abs_error"]["ez"] < 1e-10  # the model's error_names
    assert (tmp_path / "sim" / "trace.csv").read_text().startswith("t,w1,ex,ey,ez,u_TM")
    r = run("simulate", str(tmp_path / "orb"), "--set", "w1=1", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "Omega" in r.stderr


@pytest.mark.slow
def test_report_produces_every_figure_from_a_small_grid(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "regsym", *a], capture_output=True, text=True)  # noqa: E731
    r = run(
        "baseline",
        "helicopter",
        "--method",
        "disc",
        "--radius",
        "6",
        "--set",
        "Omega=1.0",
        "--out",
        str(tmp_path / "disc"),
    )
    assert r.returncode == 0, r.stderr
    cfg = tmp_path / "grid.toml"
    cfg.write_text(
        "[w1]\nstart = 2.0\nstop = 5.0\nstep = 1.5\n[Omega]\nstart = 1.0\nstop = 1.0\nstep = 0.5\n[sim]\nT = 2.0\n"
    )
    r = run("grid", str(tmp_path / "disc"), "--config", str(cfg), "--out", str(tmp_path / "grid"))
    assert r.returncode == 0, r.stderr
    r = run("report", str(tmp_path / "grid"))
    assert r.returncode == 0, r.stderr
    rep = tmp_path / "grid" / "report"
    names = [
        "grid.png",
        "histogram.png",
        "learned_maps.png",
        "loss_landscape.png",
        "trace_w1_5.0_Omega_1.0.png",
        "trace_w1_2.25_Omega_0.75.png",
        "report.md",
    ]
    for n in names:
        assert (rep / n).is_file() and (rep / n).stat().st_size > 1000, n
    text = (rep / "report.md").read_text()
    for n in names[:-1]:
        assert f"]({n})" in text
    assert "paper" in text


@pytest.mark.slow
def test_paper_stabilizer_allocation_and_its_printed_damping_floor(gen):
    """The paper's section V law on the full plant with the exact (orbit) feedforward.

    Relative damping: on the manifold the allocation returns c(w) itself. As printed
    (K_l2 damps the absolute v), the vertical error obeys, to first order in the attitude,
    m e'' + K_l2 e' + K_l1 e = -K_l2 w1'(t): checked against that linear ODE.
    """
    import torch
    from scipy.integrate import solve_ivp

    from regsym.closed_loop.paper_pd import PAPER_GAINS, paper_pd

    g = gen("helicopter")
    R, om = 2.25, 0.75
    orb = solve_orbit(g, radius=R, mu={"Omega": om})
    ff = solution_feedforward(orb)
    th = np.linspace(0, 2 * np.pi, 7)
    w = torch.tensor(np.stack([R * np.cos(th), -R * np.sin(th)], 1))
    mu = torch.full((7, 1), om, dtype=torch.float64)
    pi, c = ff(w, mu)
    u = paper_pd(g, ff, relative=True)(pi, w, mu)
    assert (u - c).abs().max() < 1e-9 * c.abs().max()

    T, dt = 6.0, 0.01
    with torch.no_grad():
        res = simulate(
            g,
            ff,
            lqr_gain(g).K,
            [[R, 0.0]],
            [[om]],
            T=T,
            dt=dt,
            record_every=1,
            controller=paper_pd(g, ff, relative=False),
        )
    assert not res.diverged[0]
    m, k1, k2 = 4.9, PAPER_GAINS["K_l1"], PAPER_GAINS["K_l2"]
    ode = solve_ivp(
        lambda t, y: [y[1], (-k2 * y[1] - k1 * y[0] + k2 * R * om * np.sin(om * t)) / m],
        (0, T),
        [0.0, 0.0],
        t_eval=res.times,
        rtol=1e-10,
        atol=1e-13,
    )
    e_sim = res.traces["e"][0, :, 2]
    assert np.abs(e_sim).max() > 1e-4  # the printed law's floor is real
    # 6 % here: the unregulated horizontal drift couples in through the thrust axis' tilt
    assert np.abs(e_sim - ode.y[0]).max() < 0.1 * np.abs(ode.y[0]).max()


def test_row_aligned_orbit_feedforward_survives_a_diverged_row(gen):
    import torch

    from regsym.closed_loop.orbit_feedforward import stacked_orbit_feedforward

    g = gen("helicopter")
    orbs = [solve_orbit(g, radius=1.0, mu={"Omega": 0.5}), solve_orbit(g, radius=2.0, mu={"Omega": 0.75})]
    K = lqr_gain(g).K
    offset = np.zeros((2, 12))
    offset[0, 0] = 1e4  # row 0 leaves the state bound at once
    with torch.no_grad():
        both = simulate(
            g, stacked_orbit_feedforward(g, orbs), K, [[1.0, 0.0], [2.0, 0.0]], [[0.5], [0.75]], T=2.0, x_offset=offset
        )
        alone = simulate(g, solution_feedforward(orbs[1]), K, [[2.0, 0.0]], [[0.75]], T=2.0)
    assert both.diverged.tolist() == [True, False]
    assert np.abs(both.mean_abs_error[1] - alone.mean_abs_error[0]).max() < 1e-12


def test_report_traces_run_the_grids_own_loop(gen, tmp_path):
    """The report's showcase traces use the grid's LQR weights and stabilizer, so a trace's largest
    error is the grid's figure for its cell; with the default weights instead it is not."""
    from regsym.closed_loop.grid.config import Lqr, load_grid_config
    from regsym.closed_loop.grid.run import run_grid
    from regsym.closed_loop.report import traces

    g = gen("pendulum")
    sol = PendulumClosedForm(gen=g, formulation="general", arrays={})
    sol.scale_u = 1.05  # a feedforward 5 % off: the error is the stabilizer's to hold down
    path = tmp_path / "grid.toml"
    path.write_text(
        "[w1]\nstart = 0.5\nstop = 1.0\nstep = 0.5\n[Omega]\nstart = 0.8\nstop = 0.8\nstep = 0.5\n"
        "[sim]\nT = 3.0\n[lqr]\nq = 30.0\nr = 0.5\n"
    )
    cfg = load_grid_config(path)
    cells = run_grid(g, sol, cfg, feedforward="per-stage")["cells"]
    name = next(k for k in cells[0] if k.startswith("max_abs_"))
    pts = [(c["w1"], c["Omega"]) for c in cells]
    tr = traces(sol, pts, cfg.sim, cfg.lqr, cfg.stabilizer)
    default = traces(sol, pts, cfg.sim, Lqr(), cfg.stabilizer)
    for k, c in enumerate(cells):
        assert c[name] > 1e-4  # a real error, not round-off
        assert abs(tr["ez"][k].max() - c[name]) <= 1e-9 * c[name], (tr["ez"][k].max(), c[name])
        assert abs(default["ez"][k].max() - c[name]) > 1e-3 * c[name]
