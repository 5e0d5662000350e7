"""The grid's feedforward, computed once per cell (Fourier series along each cell's orbit), and
the plant through its generated C, against the Solution evaluated at every RK4 stage and the torch
plant (the earlier path, kept as the second method)."""

import numpy as np
import pytest
import torch

from regsym.closed_loop.grid.config import GridConfig, OmegaAxis, Sim, W1Axis
from regsym.closed_loop.grid.run import run_grid
from regsym.closed_loop.orbit_feedforward import solution_orbit_feedforward, stage_band
from regsym.closed_loop.simulate import solution_feedforward


@pytest.fixture(scope="module")
def pinn(short_helicopter_pinn):
    return short_helicopter_pinn  # conftest.py: one short training, shared with the other module


def test_fourier_grid_gives_the_per_stage_errors(pinn):
    cfg = GridConfig(
        w1=W1Axis(start=1.5, stop=4.5, step=3.0), Omega=OmegaAxis(start=0.5, stop=1.25, step=0.75), sim=Sim(T=2.0)
    )
    with torch.no_grad():
        new = run_grid(pinn.gen, pinn, cfg)
        old = run_grid(pinn.gen, pinn, cfg, feedforward="per-stage")
    assert new["summary"]["feedforward"]["kind"] == "fourier" and old["summary"]["feedforward"]["kind"] == "per-stage"
    assert new["summary"]["feedforward"]["rows_direct"] == 0
    simulated = 0
    for a, b in zip(old["cells"], new["cells"]):
        assert (a["feasible"], a["diverged"]) == (b["feasible"], b["diverged"])
        keys = [k for k in a if k.startswith(("mean_abs_", "max_abs_")) and a[k] is not None]
        assert keys == [k for k in b if k.startswith(("mean_abs_", "max_abs_")) and b[k] is not None]
        assert all(abs(a[k] - b[k]) <= 1e-9 for k in keys), (a, b)
        simulated += bool(keys) and a["mean_abs_ez"] > 1e-7  # a real, nonzero error is compared
    assert simulated >= 2


def test_fourier_feedforward_is_the_solution_within_its_band_and_outside_it(pinn):
    g = pinn.gen
    radii, mu = np.array([1.0, 3.0, 5.5]), np.array([[0.5], [1.0], [0.75]])
    band = stage_band(g, np.column_stack([radii, 0 * radii]), mu, 0.01, 3000)
    assert np.all(band[:, 0] < 0) and np.all(band[:, 1] > 0)
    ff, info = solution_orbit_feedforward(pinn, radii, mu, band)
    assert info["rows_direct"] == 0 and info["max_interpolation_error"] < 1e-12
    rng = np.random.default_rng(1)
    th = rng.uniform(0, 2 * np.pi, (3, 40))
    e = band[:, :1] + (band[:, 1:] - band[:, :1]) * rng.uniform(0, 1, (3, 40))
    r = radii[:, None] * (1 + e)
    W = torch.tensor(np.stack([r * np.cos(th), -r * np.sin(th)], -1))
    M = torch.tensor(mu)

    def reference(W):
        pi, c = solution_feedforward(pinn)(W.reshape(-1, 2), np.repeat(mu, W.shape[1], 0))
        return pi.reshape(3, -1, pi.shape[-1]), c.reshape(3, -1, c.shape[-1])

    def rel(a, b):
        return float((torch.abs(a - b) / torch.clamp(torch.abs(b), min=1.0)).max())

    (pi, c), (pi_r, c_r) = ff.along(W, M), reference(W)
    assert max(rel(pi, pi_r), rel(c, c_r)) < 1e-12
    pi1, c1 = ff(W[:, 0], M)  # one point per row
    assert max(rel(pi1, pi_r[:, 0]), rel(c1, c_r[:, 0])) < 1e-12
    # beyond its band, and where no N reaches tol, a row is the Solution itself
    W_out = W * (1 + 3 * float(band[:, 1].max()))
    (pi, c), (pi_r, c_r) = ff.along(W_out, M), reference(W_out)
    assert max(rel(pi, pi_r), rel(c, c_r)) < 1e-14
    ff2, info2 = solution_orbit_feedforward(pinn, radii, mu, band, harmonics=(2,))
    assert info2["rows_direct"] == 3
    (pi, c), (pi_r, c_r) = ff2.along(W, M), reference(W)
    assert max(rel(pi, pi_r), rel(c, c_r)) < 1e-14


def test_simulate_with_the_orbit_feedforward_from_any_phase_gives_the_per_stage_errors(pinn):
    from regsym.closed_loop.orbit_feedforward import orbit_feedforward
    from regsym.closed_loop.simulate import lqr_gain, simulate

    g = pinn.gen
    K = lqr_gain(g).K
    w0, mu = [[2.0 * np.cos(2.0), 2.0 * np.sin(2.0)]], [[0.75]]  # off the cells' start phase
    with torch.no_grad():
        ff, info = orbit_feedforward(pinn, w0, mu, 2.0, 0.01)
        new = simulate(g, ff, K, w0, mu, T=2.0, record_every=10)
        old = simulate(g, solution_feedforward(pinn), K, w0, mu, T=2.0, record_every=10)
    assert info["rows_direct"] == 0 and not old.diverged[0] and old.mean_abs_error[0, 2] > 1e-7
    assert np.abs(new.mean_abs_error - old.mean_abs_error).max() < 1e-9
    assert np.abs(new.traces["u"] - old.traces["u"]).max() < 1e-9


@pytest.mark.parametrize("model", ["helicopter", "pendulum"])
def test_c_plant_is_the_torch_plant(gen, model):
    from regsym.closed_loop.simulate import c_plant

    g = gen(model)
    meta = g.meta
    rng = np.random.default_rng(2)
    x, u, w = (torch.tensor(rng.normal(size=(37, len(meta[k])))) for k in ("states", "inputs", "exo_states"))
    u = u.abs()  # the helicopter has u_TM**1.5 and u_TT**1.5
    mu = torch.tensor(rng.uniform(0.25, 1.5, (37, len(meta["exo_params"]))))
    f = c_plant(g)
    assert f is not None
    ref = g.torch.dynamics(x, u, w, mu)
    got = f(x, u, w, mu)
    assert got.shape == ref.shape and torch.all(torch.isfinite(ref))
    assert float((torch.abs(got - ref) / (1 + torch.abs(ref))).max()) < 1e-13
