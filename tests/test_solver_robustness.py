"""The classical solvers on any plant (issue 11, items 1-4): right, or refusing loudly.

1. trim: a rank-revealing, damped least-squares Newton, the same answer every call, also
   where the Jacobian at the start sigma = 0 is rank-deficient (a thrust-like input at 0);
2. orbit collocation: convergence judged relative to each unknown's size (an input of size 10^4);
3. disc collocation: its r = 0 node is the trim, not a circle of radius 1e-9;
4. Taylor series: a singular degree operator is a NumericalError naming the degree, the null
   space's dimension and its unknowns; a divergent series is marked invalid where its terms stop
   decaying or its estimated truncation error exceeds tol, at the requested radius, with a warning.

Plants written here (derived into a temporary folder): ``pvtol`` (planar thrust-vectoring
body in a steady side wind, no input bounds; its Jacobian at sigma = 0 has a zero column, the
thrust T ~ 10), ``heavy_pendulum`` (the shipped pendulum with M = 12000: u ~ 5e4) and
``resonant`` (an undamped oscillator in the zero dynamics at frequency 2 Omega). Each has a
closed-form reference here, written without regsym.
"""

import textwrap
import warnings

import numpy as np
import pytest
import torch
from references import reference

from regsym.errors import NumericalError, SeriesWarning
from regsym.solution.baseline.disc import solve_disc
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.loader import load_solution
from regsym.solution.protocol import steady_state
from regsym.solution.steady import lm_step, newton, trim

PVTOL = """
import sympy as sp
px, vx, pz, vz, phi, q = sp.symbols("px vx pz vz phi q", real=True)
T, tau = sp.symbols("T tau", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
g, c_d, b_q, a_z, F_w = sp.symbols("g c_d b_q a_z F_w", positive=True)
states = [px, vx, pz, vz, phi, q]
inputs = [T, tau]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 1.5
params = {g: 9.81, c_d: 0.4, b_q: 0.8, a_z: 0.5, F_w: 1.5}
f = [vx, T * sp.sin(phi) - c_d * vx - F_w, vz, T * sp.cos(phi) - g - c_d * vz, q, tau - b_q * q]
h = [px - w1, pz - a_z * w2]
s = [Omega * w2, -Omega * w1]
"""
PV = {"g": 9.81, "c_d": 0.4, "b_q": 0.8, "a_z": 0.5, "F_w": 1.5}

HEAVY_PENDULUM = """
import sympy as sp
theta, omega = sp.symbols("theta omega", real=True)
u = sp.Symbol("u_tau", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
g, l, M, b = sp.symbols("g l M b", positive=True)
states = [theta, omega]
inputs = [u]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 1.5
params = {g: 9.81, l: 0.5, M: 12000.0, b: 0.3}
f = [omega, -(g / l) * sp.sin(theta) - b / (M * l**2) * omega + u / (M * l**2)]
h = [theta - w1]
s = [Omega * w2, -Omega * w1]
"""

RESONANT = """
import sympy as sp
x1, z1, z2 = sp.symbols("x1 z1 z2", real=True)
u1 = sp.Symbol("u1", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
om0 = sp.Symbol("om0", positive=True)
states = [x1, z1, z2]
inputs = [u1]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
params = {om0: 1.0}
f = [u1, om0 * z2, -om0 * z1 + x1 + x1**2]
h = [x1 - w1]
s = [Omega * w2, -Omega * w1]
"""


@pytest.fixture(scope="module")
def plants(tmp_path_factory):
    """{name: Generated} of the plants above, derived into a temporary folder."""
    from regsym.symbolic.codegen import write_generated
    from regsym.symbolic.derive import derive
    from regsym.symbolic.generated import load_generated
    from regsym.symbolic.model import load_model

    root = tmp_path_factory.mktemp("plants")
    out = {}
    for name, text in (("pvtol", PVTOL), ("heavy_pendulum", HEAVY_PENDULUM), ("resonant", RESONANT)):
        p = root / f"{name}.py"
        p.write_text(textwrap.dedent(text))
        write_generated(derive(load_model(p)), root=root / "gen")
        out[name] = load_generated(p, root=root / "gen")
    return out


def pvtol_reference(w, om):
    """Exact steady state of pvtol: the outputs fix px = w1, pz = a w2; the required force
    (Fx, Fz) = (ax + c vx + F, g + az + c vz) gives T = |F|, phi = atan2(Fx, Fz); q = L_s phi,
    tau = L_s q + b q, with L_s of the linear forces in closed form."""
    w1, w2 = w[:, 0], w[:, 1]
    g, c, b, a, F = (PV[k] for k in ("g", "c_d", "b_q", "a_z", "F_w"))
    Fx = -(om**2) * w1 + c * om * w2 + F
    Fz = g - a * om**2 * w2 - c * a * om * w1
    dFx = -(om**3) * w2 - c * om**2 * w1
    dFz = a * om**3 * w1 - c * a * om**2 * w2
    ddFx = om**4 * w1 - c * om**3 * w2
    ddFz = a * om**4 * w2 + c * a * om**3 * w1
    D = Fx**2 + Fz**2
    num = Fz * dFx - Fx * dFz
    q = num / D
    dq = (Fz * ddFx - Fx * ddFz) / D - num * 2 * (Fx * dFx + Fz * dFz) / D**2
    return {
        "px": w1,
        "vx": om * w2,
        "pz": a * w2,
        "vz": -a * om * w1,
        "phi": np.arctan2(Fx, Fz),
        "q": q,
        "T": np.hypot(Fx, Fz),
        "tau": dq + b * q,
    }


def heavy_pendulum_reference(w, om):
    M, l, g, b = 12000.0, 0.5, 9.81, 0.3
    u = M * l**2 * (-(om**2) * w[:, 0] + g / l * np.sin(w[:, 0])) + b * om * w[:, 1]
    return {"theta": w[:, 0], "omega": om * w[:, 1], "u_tau": u}


def circle(r, n=48, phase=0.037):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False) + phase
    return np.column_stack([r * np.cos(th), -r * np.sin(th)])


def names(g):
    return g.meta["states"] + g.meta["inputs"]


def rel_err(ss, ref, keys):
    return max(float(np.max(np.abs(ss[k] - ref[k]) / np.maximum(1.0, np.abs(ref[k])))) for k in keys)


# --- 1. trim ------------------------------------------------------------------------------------


def _trim_system(g, om):
    form = g.formulation()
    k = len(form["sigma"])
    res = g.residual_fn(form["name"])
    z = torch.zeros(k, dtype=torch.float64)
    mu = torch.tensor([om], dtype=torch.float64)
    w0 = torch.zeros(2, dtype=torch.float64)
    return lambda s: res(s, z, z, w0, mu), k


def test_step_at_a_rank_deficient_start_is_the_minimum_norm_step_every_time(plants):
    """pvtol at sigma = 0: T = 0 zeroes the column of phi. torch's default lstsq driver (gelsy)
    returned a zero step in some calls there (18 of 300 here, 280 of 300 in the issue); the SVD
    step is the minimum-norm least-squares step in every call."""
    fun, k = _trim_system(plants["pvtol"], 0.8)
    x = torch.zeros(k, dtype=torch.float64)
    J = torch.func.jacrev(fun)(x).numpy()
    r = fun(x).numpy()
    assert np.linalg.matrix_rank(J) == k - 1
    want = -np.linalg.pinv(J) @ r
    steps = np.array([lm_step(J, r) for _ in range(300)])
    assert np.abs(steps - want).max() < 1e-12 * np.abs(want).max()
    assert np.all(np.abs(steps).max(axis=1) > 1.0)


def test_newton_restarts_where_the_first_start_cannot_move():
    """x^2 = 4 from x = 0: the Jacobian is 0 there, no step can help; a further start converges."""
    x = newton(lambda z: z**2 - 4.0, np.zeros(1))
    assert abs(abs(float(x[0])) - 2.0) < 1e-14
    with pytest.raises(NumericalError, match="did not converge from 4 start"):
        newton(lambda z: z**2 + 1.0, np.zeros(1))


def _helicopter_full_trim():
    """The helicopter's hover from the 15 full sympy rows by scipy (tests/test_trim_and_exact_models)."""
    from conftest import _eqs
    from test_trim_and_exact_models import _full_trim

    eqs = _eqs("helicopter")
    return _full_trim(eqs, dict(eqs.model.params))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pvtol", "nmp_scalar", "poly_cascade", "helicopter"])
def test_trim_repeated_300_times_always_equals_the_reference(plants, gen, name):
    g = plants[name] if name in plants else gen(name)
    if name == "helicopter":
        full = _helicopter_full_trim()
        ref = {k: full[k] for k in ("phi", "theta", "u_b", "u_TM", "u_TT", "u_a")}
    for i in range(300):
        om = (0.25, 0.8, 1.5)[i % 3]
        t = trim(g, {"Omega": om} if name != "helicopter" else None)
        if name == "pvtol":
            ref = pvtol_reference(np.zeros((1, 2)), om)
        elif name != "helicopter":
            ref = reference(name, np.zeros((1, 2)), np.array([[om]]))
        for k, v in ref.items():
            assert t[k] == pytest.approx(float(np.ravel(v)[0]), abs=1e-10 if name == "helicopter" else 1e-12), (i, k)
        assert t["feasible"] is True


# --- 2. orbit collocation: relative convergence -----------------------------------------------


@pytest.mark.parametrize("radius,om", [(1.0, 0.8), (1.5, 0.25)])
def test_orbit_with_an_input_of_size_1e4_converges(plants, radius, om):
    """u ~ 5e4: the absolute 1e-11 on the interpolant change (and 1e-13 on Newton's residual)
    sat below its round-off: "harmonics did not converge by N = 256" before, on both orbits."""
    g = plants["heavy_pendulum"]
    sol = solve_orbit(g, radius=radius, mu={"Omega": om})
    assert sol.metrics["noise_limited"] is False and sol.metrics["harmonics"] <= 64
    w = circle(radius)
    mu = np.full((len(w), 1), om)
    ref = heavy_pendulum_reference(w, mu[:, 0])
    assert np.abs(ref["u_tau"]).max() > 2e4
    assert rel_err(steady_state(sol, w, mu), ref, names(g)) < 1e-12


def test_orbit_of_a_thrust_plant_at_high_frequency_converges(plants):
    """pvtol at Omega = 1.5: T ~ 10 and tau reached through four derivatives of the outputs, so
    round-off is amplified like (N Omega)^4: Newton steps taken from round-off made the changes grow
    with N and it failed ("harmonics did not converge") before. tau is right to 1e-10 (the
    general formulation's conditioning), every other unknown to 1e-11."""
    g = plants["pvtol"]
    sol = solve_orbit(g, radius=1.5, mu={"Omega": 1.5})
    w = circle(1.5)
    mu = np.full((len(w), 1), 1.5)
    ref = pvtol_reference(w, 1.5)
    assert np.ptp(ref["tau"]) > 1.0 and np.abs(ref["T"]).max() > 10
    ss = steady_state(sol, w, mu)
    assert rel_err(ss, ref, [n for n in names(g) if n != "tau"]) < 1e-11
    assert rel_err(ss, ref, ["tau"]) < 1e-9


def test_orbit_keeps_the_best_resolved_harmonics_when_refinement_only_adds_round_off(gen):
    """A tolerance below round-off: the changes stop falling; the best-resolved N is kept and
    flagged (noise_limited, relative_change) instead of refused, and it is still exact."""
    g = gen("pendulum")
    sol = solve_orbit(g, radius=1.2, mu={"Omega": 0.8}, tol=1e-17, n_max=64)
    assert sol.metrics["noise_limited"] is True and sol.metrics["relative_change"] < 1e-14
    w = circle(1.2)
    mu = np.full((len(w), 1), 0.8)
    assert rel_err(steady_state(sol, w, mu), reference("pendulum", w, mu), names(g)) < 1e-13
    with pytest.raises(NumericalError, match="harmonics did not converge"):
        solve_orbit(g, radius=1.2, mu={"Omega": 0.8}, tol=1e-30, n_max=16)


# --- 3. disc collocation: the r = 0 node ---------------------------------------------------------


def test_disc_r0_node_is_the_trim_without_bias(gen):
    """poly_cascade (x3 quadratic in w): at w = 0 the disc equals the exact trim to round-off
    (it was solved on r = 1e-9 and off by 1e-9 in x1 and x2 before)."""
    g = gen("poly_cascade")
    sol = solve_disc(g, radius=0.3, mu={"Omega": 0.7}, n_start=4, n_max=4)
    assert sol.arrays["radii"][0] == 0.0
    mu = np.array([[0.7]])
    for w in (np.zeros((1, 2)), np.array([[1e-12, 0.0]]), np.array([[0.0, -1e-10]])):
        ss = steady_state(sol, w, mu)
        assert rel_err(ss, reference("poly_cascade", w, mu), names(g)) < 1e-14, w


# --- 4. Taylor series ----------------------------------------------------------------------------


def test_taylor_singular_degree_operator_is_a_clear_numerical_error(plants):
    """resonant: the zero dynamics oscillate at om0 = 1 = 2 Omega, so the degree-2 operator is
    singular (no bounded quadratic part): a NumericalError naming the degree, the null space's
    dimension and its unknowns, not numpy's LinAlgError."""
    g = plants["resonant"]
    with pytest.raises(NumericalError) as exc:
        solve_taylor(g, order=3, mu={"Omega": 0.5}, radius=1.0)
    msg = str(exc.value)
    assert "degree-2 operator is singular" in msg and "null space of dimension 2" in msg, msg
    assert "pi_z1" in msg and "pi_z2" in msg and "pi_x1" not in msg and "c_u1" not in msg, msg
    # away from the resonance the same plant is fine
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SeriesWarning)
        sol = solve_taylor(g, order=3, mu={"Omega": 0.8}, radius=0.5)
    assert np.all(np.isfinite(sol.arrays["sig_3"]))


def test_taylor_divergent_series_is_marked_invalid_at_the_requested_radius(gen, tmp_path):
    """poly_cascade at Omega = 1.5: the inputs (Cramer's rule, det = 2 + x1^2 + x3^2) have complex
    poles; order 7 at |w| = 1.5 is off by 1.1 in u1. It warns, and marks invalid every point where
    its error exceeds the tolerance; the points it keeps are within it. (In the general
    formulation: the reduced one's unknowns z1, z2 are polynomials in w, and its series is exact.)"""
    g = gen("poly_cascade")
    with pytest.warns(SeriesWarning, match="stop decaying beyond"):
        sol = solve_taylor(g, order=7, mu={"Omega": 1.5}, radius=1.5, formulation="general")
    m = sol.metrics
    assert 1.0 < m["decay_radius"] < 1.5 and m["converges_on_disc"] is False
    assert 0.2 < m["valid_radius"] < 0.6 and m["valid_on_disc"] is False
    assert [float(r) for r in m["residual_on_circles"]["7"]] == [0.375, 0.75, 1.125, 1.5]
    back = load_solution(sol.save(tmp_path / "tay"))
    for s in (sol, back):
        for r in (0.1, 0.3, 0.5, 1.0, 1.5):
            w = circle(r)
            mu = np.full((len(w), 1), 1.5)
            ss = steady_state(s, w, mu)
            ref = reference("poly_cascade", w, mu)
            err = np.max([np.abs(ss[k] - ref[k]) / np.maximum(1, np.abs(ref[k])) for k in names(g)], axis=0)
            est = s.error_estimate(w, mu)
            assert np.all(err[ss["valid"]] <= s.tol), r
            assert np.all(ss["valid"] == (err <= s.tol)) or r in (0.3, 0.5), r  # only near the edge may they differ
            assert np.all((est >= 0.5 * err) & (est <= 3 * err + 1e-15)), r  # the estimate tracks the error
        w = circle(1.5)
        assert not s.valid(w, np.full((len(w), 1), 1.5)).any()
        assert "stop decaying" in s.invalid_reason(w[:1], np.array([[1.5]]))[0]
    back.tol = 1e-2  # eval --tol: a looser tolerance widens the valid region, never past the decay radius
    assert back.valid(circle(0.7), np.full((48, 1), 1.5)).all()
    assert not back.valid(circle(1.45), np.full((48, 1), 1.5)).any()


def test_taylor_convergent_series_is_valid_on_its_disc_without_warning(gen):
    g = gen("nmp_scalar")
    with warnings.catch_warnings():
        warnings.simplefilter("error", SeriesWarning)
        sol = solve_taylor(g, order=9, mu={"Omega": 0.25}, radius=1.0)
    assert sol.metrics["valid_on_disc"] and sol.metrics["converges_on_disc"]
    w = circle(1.0)
    mu = np.full((len(w), 1), 0.25)
    ss = steady_state(sol, w, mu)
    assert ss["valid"].all()
    assert rel_err(ss, reference("nmp_scalar", w, mu), names(g)) < sol.tol
