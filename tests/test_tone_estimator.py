"""Every tone's frequency estimated online from one measured signal (the sum of the tones' first
states and a bias), alone and in the closed loop, against the true exosystem: a zero dynamics
driven by the square of two tones plus a bias, whose steady state at any frequencies is the
Sylvester equation's (scipy, not regsym); and the refusals of what the estimator cannot tell."""

import numpy as np
import pytest
import torch
from test_torus import SQUARE, _derived, sylvester_pi_z

from regsym.closed_loop.simulate import lqr_gain
from regsym.closed_loop.simulate_estimated import estimator_for, simulate_estimated, tone_parameters
from regsym.closed_loop.tone_estimator import ToneEstimator
from regsym.errors import InputError
from regsym.solution.baseline.common import exo_flow
from regsym.solution.baseline.taylor import solve_taylor

LO, HI = np.array([0.5, 1.0]), np.array([0.8, 1.4])  # SQUARE's ranges of Om1 and Om2


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    return _derived(tmp_path_factory.mktemp("square"), "two_tone_square", SQUARE)


def _run(est, w_of_t, omega0, T=60.0, dt=0.01):
    """The estimator alone by RK4 on the measured signal of the exact flow w_of_t, one row per
    guess omega0 [B, T]; (Om_hat [B, T], max |w_hat - w| [B]) at T."""
    B = len(omega0)

    def y(t):
        return est.measure(torch.as_tensor(np.repeat(w_of_t(t), B, 0)))

    eta = est.initial_guess(y(0.0), torch.as_tensor(omega0))
    for k in range(int(round(T / dt))):
        t = k * dt
        k1 = est.rhs(eta, y(t))
        k2 = est.rhs(eta + 0.5 * dt * k1, y(t + 0.5 * dt))
        k3 = est.rhs(eta + 0.5 * dt * k2, y(t + 0.5 * dt))
        k4 = est.rhs(eta + dt * k3, y(t + dt))
        eta = eta + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return est.omegas(eta).numpy(), (est.w_hat(eta) - torch.as_tensor(w_of_t(T))).abs().max(1).values.numpy()


def test_two_tones_and_a_bias_are_estimated_from_their_sum(square):
    """From guesses at opposite corners of the frequency box (one row each), the estimate of both
    frequencies and of the whole exosystem state (both tones' phases and amplitudes, the bias)
    converges to the truth of w(t) (the exact flow) from y = w1 + w3 + b alone."""
    _, g = square
    w0, mu = np.array([0.9, 0.2, 0.5, -0.3, 0.25]), np.array([0.63, 1.17])
    est = ToneEstimator(g.tones, 4, 5, [1, 0, 1, 0, 1], LO, HI)

    def w_of_t(t):
        return exo_flow(g, w0, mu, [t])

    om, w_err = _run(est, w_of_t, [[0.5, 1.4], [0.8, 1.0]])
    assert np.abs(om - mu).max() < 1e-6, om
    assert np.all(w_err < 1e-5), w_err
    # a correct guess of the frequencies with a wrong state still starts off and comes back
    om, w_err = _run(est, w_of_t, [mu.tolist()], T=5.0)
    assert np.abs(om[0] - mu).max() > 1e-4


def _exact_feedforward(w, mu):
    """The steady state of SQUARE at any (w, mu): x1 = w1 + w3 + b, z = w' P(mu) w (Sylvester),
    u1 = Om1 w2 + Om2 w4."""
    W, M = w.numpy(), mu.numpy()
    z = np.array([sylvester_pi_z(W[i : i + 1], *M[i])[0] for i in range(len(W))])
    x1 = W[:, 0] + W[:, 2] + W[:, 4]
    u1 = M[:, 0] * W[:, 1] + M[:, 1] * W[:, 3]
    return torch.as_tensor(np.column_stack([x1, z])), torch.as_tensor(u1[:, None])


def test_the_closed_loop_regulates_on_the_estimated_frequencies(square):
    """Certainty equivalence with the exact steady state at the estimated frequencies: every row's
    estimate converges, and over the last third of the run its tracking error is that of the same
    loop given the true frequencies and state (1e-16) within 1e-6: after 100 s the estimate is within
    1e-11 and what is left is its last transient (3.5e-7 and 5e-9 over [67, 100] s; RK4 at 0.02 s)."""
    _, g = square
    assert tone_parameters(g, LO, HI) == [0, 1]
    w0 = np.array([[0.9, 0.0, 0.5, 0.0, 0.2], [0.4, 0.3, 0.5, 0.1, -0.3]])
    mu = np.array([[0.55, 1.3], [0.75, 1.05]])
    L = lqr_gain(g, q=10.0, r=1.0)
    W, MU = np.vstack([w0, w0]), np.vstack([mu, mu])
    known = np.array([False, False, True, True])
    res = simulate_estimated(
        g,
        _exact_feedforward,
        L.K,
        W,
        MU,
        omega_range=(LO, HI),
        estimator=ToneEstimator(g.tones, 4, 5, [1, 0, 1, 0, 1], LO, HI),
        omega0=[0.65, 1.2],
        known=known,
        T=100.0,
        dt=0.02,
    )
    assert not res.diverged.any()
    assert res.omega_final.shape == (4, 2) and np.abs(res.omega_final - MU).max() < 1e-9
    assert np.all(np.isfinite(res.t_converged[:2])) and np.all(res.t_converged[:2] < 45)
    last = res.mean_abs_error_last[:, 0]
    assert np.all(last[2:] < 1e-9) and np.all(last[:2] < 1e-6), last
    assert res.mean_abs_error[:2, 0].min() > 1e-3  # the estimate's transient was felt: the test can fail


def test_what_the_estimator_cannot_tell_is_refused(square):
    _, g = square
    overlap = r"Om1, Om2: the tones' frequency ranges \[0.2, 0.8\] and \[0.5, 0.9\] overlap"
    with pytest.raises(InputError, match=overlap):
        ToneEstimator([(0, 1), (2, 3)], None, 4, [1, 0, 1, 0], [0.2, 0.5], [0.8, 0.9], names=["Om1", "Om2"])
    with pytest.raises(InputError, match="valid at Om1 = 0.6 only"):
        estimator_for(solve_taylor(g, order=2, mu={"Om1": 0.6, "Om2": 1.1}), "series")
    with pytest.raises(InputError, match="at most one bias"):
        ToneEstimator(g.tones, 4, 6, [1, 0, 1, 0, 1, 1], LO, HI)


def test_simulate_estimating_the_tones_of_a_series_at_one_frequency_is_refused(square, tmp_path):
    """`regsym simulate --estimate-omega` needs a Solution over a range of each tone's frequency:
    a series at one (Om1, Om2) is refused by name before any simulation, and nothing is written."""
    import os
    import subprocess
    import sys

    path, g = square
    solve_taylor(g, order=2, mu={"Om1": 0.6, "Om2": 1.1}).save(tmp_path / "series")
    cmd = [sys.executable, "-m", "regsym", "simulate", str(tmp_path / "series"), "--estimate-omega"]
    cmd += ["--set", "w1=0.5", "--set", "Om1=0.6", "--set", "Om2=1.1", "--out", str(tmp_path / "run")]
    env = {**os.environ, "REGSYM_GENERATED": str(path.parent / "gen")}
    run = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert run.returncode == 2 and "valid at Om1 = 0.6 only" in run.stderr, run.stderr
    assert not (tmp_path / "run").exists()
