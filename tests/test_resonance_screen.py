"""The Taylor series' resonance screen (per degree: its regime, and the operator's eigenvalue
nearest a zero of the linearised rows) in continuous and discrete time, and sampled tones whose
angle per step is a rational multiple of pi (a finite orbit).

Referees, none of them regsym code: the zero dynamics' eigenvalue read off each model's
equations (nmp_scalar: z' = a_z z + ..., its closed form's denominators i k Omega - a_z; the
Stein plant: z+ = a z + x1^2, whose pole is a), the operators' eigenvalues i k Omega and
exp(i k Om) written here, and the sampled pendulum's closed form at any angle per step.
"""

import warnings

import numpy as np
import pytest
from test_discrete import STEIN, H, sampled_closed_form, worst
from test_torus import _derived

from regsym.closed_loop.discrete import simulate_discrete
from regsym.closed_loop.simulate import lqr_gain
from regsym.errors import NumericalError
from regsym.paths import MODELS_DIR
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.steady import orbit_w
from regsym.symbolic.generated import load_generated
from regsym.symbolic.model import load_model


def _nearest_by_hand(eigenvalues, zero: complex) -> float:
    return min(abs(lam - zero) for lam in eigenvalues) / max(1.0, abs(zero))


def test_continuous_time_the_screen_finds_the_zero_dynamics_and_its_distance_to_k_omega():
    params = {str(k): float(v) for k, v in load_model(MODELS_DIR / "nmp_scalar.py").params.items()}
    a_z, om = params["a_z"], 1.3
    sol = solve_taylor(load_generated("nmp_scalar"), order=5, radius=1.0, mu={"Omega": om}, warn=False)
    assert sol.metrics["regime"].startswith("square")
    for line in sol.metrics["degrees"]:
        d = line["degree"]
        near = line["nearest_resonance"]
        assert line["regime"] == "regular"
        assert np.isclose(complex(*near["zero"]), a_z, atol=1e-9)  # z' = a_z z: the one zero
        ks = range(-d, d + 1, 2)  # L_s on degree d: i k Omega, k = d, d - 2, ..., -d
        assert np.isclose(near["distance"], _nearest_by_hand([1j * k * om for k in ks], a_z), rtol=1e-9)


def test_discrete_time_the_screen_names_a_resonance_and_measures_a_near_one(tmp_path):
    # z+ = 0.6 z + x1^2: the pole 0.6; on degree d the shift's eigenvalues are exp(i k Om)
    _, g = _derived(tmp_path, "stein_plant", STEIN)
    om = 0.7
    sol = solve_taylor(g, order=4, radius=1.0, mu={"Om": om}, warn=False)
    for line in sol.metrics["degrees"]:
        near, d = line["nearest_resonance"], line["degree"]
        assert np.isclose(complex(*near["zero"]), 0.6, atol=1e-9)
        eig = [np.exp(1j * k * om) for k in range(-d, d + 1, 2)]
        assert np.isclose(near["distance"], _nearest_by_hand(eig, 0.6), rtol=1e-9)
    # z+ = -z + x1^2: the pole -1 meets exp(2 i Om) at Om = pi / 2 (x1^2's second harmonic)
    _, flip = _derived(
        tmp_path, "stein_flip", STEIN.replace("a * z + x1", "-a * z + x1").replace("{a: 0.6}", "{a: 1.0}")
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Om outside the model's range: a warning
        with pytest.raises(NumericalError, match=r"degree-2 .*no steady state.*exp\(i k Om\)") as exc:
            solve_taylor(flip, order=4, radius=1.0, mu={"Om": np.pi / 2}, warn=False)
        assert "eigenvalue -1 and the linearised rows' zero -1" in str(exc.value)
        off = np.pi / 2 + 0.05  # near it: solved, and the screen says how near
        near = solve_taylor(flip, order=4, radius=1.0, mu={"Om": off}, warn=False).metrics["degrees"][1]
    assert near["regime"] == "regular"
    assert np.isclose(near["nearest_resonance"]["distance"], abs(np.exp(2j * off) + 1), rtol=1e-9)


@pytest.mark.parametrize("q", [8, 3, 2])
def test_a_rational_angle_per_step_gives_a_finite_orbit_and_the_same_steady_state(q):
    """Omega h = 2 pi / q: the samples repeat every q steps. The solvers solve on the whole circle
    (every phase), which on each finite orbit is its periodic steady state: orbit and Taylor
    against the closed form, and a closed loop that visits q points and stays on them."""
    g = load_generated("pendulum_sampled")
    om, r = 2 * np.pi / (q * H), 0.05  # a small circle: the torque stays within its bounds
    w = orbit_w(r, np.linspace(0, 2 * np.pi, 37, endpoint=False) + 0.1)
    ref = sampled_closed_form(w, om)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Omega beyond the model's declared range: a warning
        orbit = solve_orbit(g, radius=r, mu={"Omega": om})
        series = solve_taylor(g, order=12, radius=r, mu={"Omega": om}, warn=False)
        assert worst(orbit, w, om, ref) < 1e-10
        assert worst(series, w, om, ref) < 1e-10
        res = simulate_discrete(orbit, lqr_gain(g).K, [r, 0.0], [om], steps=4 * q)
    W = res.traces["w"][0]
    assert np.allclose(W[q], W[0], atol=1e-13) and len(np.unique(np.round(W[:q], 9), axis=0)) == q
    assert not res.diverged[0] and res.max_abs_error[0, 0] < 1e-12
