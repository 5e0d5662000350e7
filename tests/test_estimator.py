"""Omega unknown: the online estimator on a pure sinusoid (with and without noise), the closed
loop with certainty-equivalence control at one cell, the [estimator] grid section, and the
refusal of a Solution for one Omega only."""

import numpy as np
import pytest

from regsym.closed_loop.estimator import EstimatorGains, FrequencyEstimator, run_on_signal
from regsym.closed_loop.simulate import lqr_gain, solution_feedforward
from regsym.closed_loop.simulate_estimated import omega_range, simulate_estimated
from regsym.errors import InputError

# (r, Omega, Omega0): guesses above and below, both ends of the helicopter's range
CASES = [(2.25, 0.75, 1.0), (0.5, 1.4, 0.4), (4.0, 0.3, 1.2)]


def _sinusoid(T, dt, noise=None):
    r, om, om0 = (np.array(c, dtype=float) for c in zip(*CASES))
    out = run_on_signal(
        FrequencyEstimator(), lambda t: r * np.cos(om * t), np.column_stack([r, 0 * r]), om0, T=T, dt=dt, noise=noise
    )
    t = out["t"][:, None]
    w_true = np.stack([r * np.cos(om * t), -r * np.sin(om * t)], axis=2)  # w' = (Omega w2, -Omega w1)
    return out, om, r, w_true


def test_estimator_converges_on_a_pure_sinusoid_from_wrong_guesses():
    out, om, r, w_true = _sinusoid(T=40.0, dt=0.02)
    err = np.abs(out["omega"] - om)
    assert np.all(err[0] > 0.2)  # it starts far off
    assert np.all(err[-1] < 1e-6)
    assert np.all(np.abs(out["w_hat"][-1] - w_true[-1]).max(axis=1) < 1e-5 * r)  # and the state with it


def test_estimator_started_at_the_truth_stays_there():
    """The filter starts at the steady state of the guessed sinusoid: a right guess has no transient."""
    est = FrequencyEstimator()
    out = run_on_signal(est, lambda t: np.array([2.0 * np.cos(0.9 * t)]), [[2.0, 0.0]], [0.9], T=10.0, dt=0.02)
    assert np.abs(out["omega"] - 0.9).max() < 1e-7  # RK4 truncation only
    wrong = run_on_signal(est, lambda t: np.array([2.0 * np.cos(0.9 * t)]), [[2.0, 0.0]], [0.91], T=10.0, dt=0.02)
    assert np.abs(wrong["omega"] - 0.91).max() > 5e-3  # a wrong start does move: the estimate is not frozen


def test_estimator_with_noise_converges_within_1e_3_and_filters_the_state():
    sigma, dt, T = 1e-3, 0.02, 40.0
    noise = sigma * np.random.default_rng(0).standard_normal((int(T / dt), len(CASES)))
    out, om, r, w_true = _sinusoid(T=T, dt=dt, noise=noise)
    last = out["t"] >= 30.0
    assert np.abs(out["omega"][last] - om).max() < 1e-3
    # the estimate of w1 is better than the measurement it comes from
    assert np.abs(out["w_hat"][last, :, 0] - w_true[last, :, 0]).mean() < 0.3 * sigma


def test_estimator_gains_are_checked():
    with pytest.raises(InputError, match="gain"):
        FrequencyEstimator(EstimatorGains(gain=-1.0))
    with pytest.raises(InputError, match="omega_max"):
        FrequencyEstimator(EstimatorGains(omega_min=2.0, omega_max=1.0))


def _pendulum_family(gen):
    """The pendulum's exact steady state, declared valid over Omega in [0.25, 1.5] (a range, as a PINN's)."""
    from test_sim import PendulumClosedForm

    return PendulumClosedForm(
        gen=gen("pendulum"),
        formulation="general",
        arrays={"mu_lo": np.array([0.25]), "mu_hi": np.array([1.5]), "radius": np.array(1.5)},
    )


def test_closed_loop_with_omega_estimated_at_one_cell(gen):
    sol = _pendulum_family(gen)
    g = sol.gen
    L = lqr_gain(g)
    res = simulate_estimated(
        g,
        solution_feedforward(sol),
        L.K,
        [[1.2, 0.0]] * 3,
        [[0.8]] * 3,
        omega_range=(0.25, 1.5),
        omega0=[1.2, 1.2, 1.6],
        known=[True, False, False],
        T=30.0,
        dt=0.05,
    )
    known, est, clamped = (res.mean_abs_error_last[k, 0] for k in range(3))
    assert not res.diverged.any()
    assert known < 1e-9  # the exact regulator, Omega known: RK4 level
    assert res.t_converged[1] < 20 and abs(res.omega_final[1] - 0.8) < 1e-5
    assert known < est < 1e-4  # certainty equivalence: near the known level once converged
    # a guess above the Solution's range: clamped for a while, says so, converges the same
    assert res.time_clamped[2] > 0 and res.time_clamped[0] == res.time_clamped[1] == 0
    assert res.t_converged[2] < 20 and clamped < 1e-4


def test_a_solution_for_one_omega_is_refused(gen, tmp_path, capsys):
    from regsym.cli.main import main
    from regsym.solution.baseline.orbit import solve_orbit

    orb = solve_orbit(gen("pendulum"), radius=1.0, mu={"Omega": 0.75})
    with pytest.raises(InputError, match=r"valid at Omega = 0\.75 only.*range of Omega"):
        omega_range(orb, "runs/orbit")
    folder = orb.save(tmp_path / "orbit")
    rc = main(
        [
            "simulate",
            str(folder),
            "--set",
            "w1=1.0",
            "--set",
            "Omega=0.75",
            "--estimate-omega",
            "--out",
            str(tmp_path / "sim"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and str(folder) in err and "orbit Solution" in err and "Omega = 0.75 only" in err
    assert not (tmp_path / "sim").exists()
    assert (
        main(
            [
                "simulate",
                str(folder),
                "--set",
                "w1=1.0",
                "--set",
                "Omega=0.75",
                "--noise",
                "1e-3",
                "--out",
                str(tmp_path / "sim"),
            ]
        )
        == 2
    )
    assert "only with --estimate-omega" in capsys.readouterr().err


def test_grid_estimator_section(gen, tmp_path):
    from regsym.closed_loop.grid.config import load_grid_config
    from regsym.closed_loop.grid.run import run_grid

    p = tmp_path / "g.toml"
    p.write_text(
        "[w1]\nstart = 1.0\nstop = 1.0\nstep = 1.0\n[Omega]\nstart = 0.8\nstop = 0.8\nstep = 1.0\n"
        "[sim]\nT = 30.0\ndt = 0.05\n[estimator]\nomega0 = 1.1\n"
    )
    cfg = load_grid_config(p)
    assert cfg.estimator.enabled and cfg.estimator.omega0 == 1.1
    p.write_text("[estimator]\nomega_zero = 1.0\n")
    with pytest.raises(InputError, match="estimator.omega_zero"):
        load_grid_config(p)
    p.write_text("[estimator]\nomega0 = 1.0\nomega0_factor = 1.5\n")
    with pytest.raises(InputError, match="not both"):
        load_grid_config(p)
    out = run_grid(gen("pendulum"), _pendulum_family(gen), cfg)
    cell, s = out["cells"][0], out["summary"]["estimator"]
    assert cell["omega0"] == 1.1 and abs(cell["omega_estimate_final"] - 0.8) < 1e-3 and cell["converged"]
    assert cell["known_mean_abs_error_last"] < 1e-9 < cell["mean_abs_error_last"] < 1e-3
    assert s["share_converged"] == 1.0 and s["ratio_to_known"] > 1


def test_lqr_weights_flag_takes_one_or_one_per_state():
    from regsym.cli.estimated import check_weights, weights

    assert weights("3") == 3.0 and weights("1,2.5") == [1.0, 2.5]
    check_weights([1.0, 2.0], ["theta", "omega"], "--lqr-q")
    with pytest.raises(InputError, match="one per state"):
        check_weights([1.0, 2.0, 3.0], ["theta", "omega"], "--lqr-q")
