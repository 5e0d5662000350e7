"""Adaptive regulation over a family: the plant's member estimated online from the measured state
(regsym.closed_loop.member_estimator), the regulator evaluated at the estimate.

Referee: family_toy's closed-form steady state (the model's docstring), written here as the
regulator, and the true member the plant runs at: the estimate must reach it and the error
vanish, where the same regulator without the estimate keeps the mismatch's error.
"""

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from regsym.closed_loop.member_estimator import simulate_member_estimated
from regsym.closed_loop.simulate import lqr_gain, simulate
from regsym.errors import InputError
from regsym.symbolic.generated import load_generated


def closed_form(w, mu):
    """family_toy's (pi, c) at w [B, 2], mu = (Omega, a) [B, 2]: x1 = w1,
    z = (a w1 - Omega w2) / (a^2 + Omega^2), u1 = (Omega w2 - sin w1) / a."""
    om, a = mu[:, 0], mu[:, 1]
    w1, w2 = w[:, 0], w[:, 1]
    z = (a * w1 - om * w2) / (a**2 + om**2)
    return torch.stack([w1, z], 1), ((om * w2 - torch.sin(w1)) / a)[:, None]


@pytest.fixture(scope="module")
def toy():
    return load_generated("family_toy")


def test_the_estimate_reaches_the_plants_member_and_the_error_vanishes(toy):
    K = lqr_gain(toy).K
    w0 = [[0.8, 0.0], [0.5, 0.3], [0.6, 0.0]]
    mu = [[1.1, 1.0], [0.7, 1.9], [0.9, 1.3]]  # the regulator's initial members: 1.0, 1.9, and the truth
    plant = [[1.1, 1.6], [0.7, 0.7], [0.9, 1.3]]
    res = simulate_member_estimated(toy, closed_form, K, w0, mu, plant_mu=plant, T=40.0, record_every=10)
    assert not res.diverged.any()
    assert np.allclose(res.member_final[:, 0], [1.6, 0.7, 1.3], atol=1e-8)
    assert np.all(res.t_converged < 20.0)
    assert np.all(res.mean_abs_error_last[:, 0] < 1e-8)  # on the manifold once the member is found
    hat = res.traces["member_hat"]
    assert 1.0 < hat[0, 0, 0] < 1.6 and 0.7 < hat[1, 0, 0] < 1.9  # its first record: on its way, not there yet
    known = simulate(toy, closed_form, K, w0, mu, T=40.0, plant_mu=plant)  # no estimate: the mismatch stays
    assert known.mean_abs_error[0, 0] > 1e-2 and known.mean_abs_error[1, 0] > 1e-2
    assert res.mean_abs_error[2, 0] < 1e-12  # started at the truth: it stays there


def test_a_member_outside_the_range_is_held_at_its_edge(toy):
    res = simulate_member_estimated(
        toy, closed_form, lqr_gain(toy).K, [[0.8, 0.0]], [[1.1, 1.0]], plant_mu=[[1.1, 2.6]], T=20.0
    )
    assert res.member_final[0, 0] == 2.0 and np.isnan(res.t_converged[0])  # projected on [0.5, 2]


def test_a_stopped_run_holds_its_estimate_and_reports_none(toy):
    """A run that leaves the state bound stops: its estimate stops too (no final value, no
    convergence time), the others go on; a run shorter than the recording interval records its
    last step."""
    K = lqr_gain(toy).K
    res = simulate_member_estimated(
        toy, closed_form, K, [[0.8, 0.0], [3.0, 0.0]], [[1.1, 1.0]] * 2, plant_mu=[[1.1, 1.6]] * 2,
        T=2.0, state_bound=2.0, record_every=10,
    )  # fmt: skip
    assert list(res.diverged) == [False, True] and "beyond 2" in res.reason[1]
    assert (
        np.isnan(res.member_final[1]).all() and np.isnan(res.t_converged[1]) and np.isfinite(res.member_final[0]).all()
    )
    held = res.traces["member_hat"][1, :, 0]
    assert np.all(held == held[0])  # stopped at its start: the estimate never moved
    assert np.isnan(res.mean_abs_error[1]).all() and np.isfinite(res.mean_abs_error[0]).all()
    short = simulate_member_estimated(
        toy, closed_form, K, [[0.8, 0.0]], [[1.1, 1.0]], plant_mu=[[1.1, 1.6]], T=0.03, dt=0.01, record_every=5
    )
    assert short.times.tolist() == [0.03] and short.traces["member_hat"].shape == (1, 1, 1)


def test_a_non_finite_error_stops_the_run():
    """RunStats: an error that is not finite (a state still finite) stops that run with its reason;
    its means are NaN, the other run's are the trapezoidal means of what it took."""
    from regsym.closed_loop.run_stats import RunStats

    st = RunStats(torch.tensor([[1.0], [1.0]]), steps=3, dt=0.1, T=0.3, state_bound=10.0)
    st.add(torch.tensor([[1.0], [float("nan")]]), 1)
    st.add(torch.tensor([[1.0], [1.0]]), 2)
    st.add(torch.tensor([[1.0], [1.0]]), 3)
    f = st.fields()
    assert list(f["diverged"]) == [False, True] and f["reason"][1] == "error non-finite" and f["t_end"][1] == 0.0
    assert f["mean_abs_error"][0, 0] == 1.0 and np.isnan(f["mean_abs_error"][1, 0])


def test_what_cannot_be_estimated_is_refused(toy, tmp_path):
    pend = load_generated("pendulum")
    with pytest.raises(InputError, match="declares no family"):
        simulate_member_estimated(pend, closed_form, np.zeros((1, 2)), [[1.0, 0.0]], [[1.0]], plant_mu=[[1.0]], T=1.0)
    with pytest.raises(InputError, match="same exosystem"):
        simulate_member_estimated(
            toy, closed_form, lqr_gain(toy).K, [[0.8, 0.0]], [[1.1, 1.0]], plant_mu=[[1.2, 1.5]], T=1.0
        )
    env = dict(os.environ)

    def regsym(*args):
        return subprocess.run(
            [sys.executable, "-m", "regsym", *map(str, args)], capture_output=True, text=True, env=env
        )

    out = tmp_path / "orbit"
    p = regsym("baseline", "family_toy", "--method", "orbit", "--radius", "0.8", "--set", "Omega=1.1", "--out", out)
    assert p.returncode == 0, p.stderr
    sim = ["simulate", out, "--set", "w1=0.8", "--set", "Omega=1.1", "--plant-set", "a=1.5", "--estimate-member"]
    p = regsym(*sim, "--out", tmp_path / "sim")
    assert p.returncode == 2 and "valid at a = 1 only" in p.stderr and not (tmp_path / "sim").exists()
