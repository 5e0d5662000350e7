"""The non-minimum-phase plant (nmp_scalar) and the polynomial two-input plant
(poly_cascade) against their exact references in tests/references.py: trim, orbit
collocation on every state and input; and the references themselves against the
model files' equations (sympy, lambdified: no regsym)."""

import numpy as np
import pytest
import sympy as sp
from references import model_module, reference
from scipy.integrate import solve_ivp

from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.protocol import steady_state
from regsym.solution.steady import trim

NEW = ("nmp_scalar", "poly_cascade")
ORBITS = {  # (radius, Omega): the exo_radius, both ends of the Omega range
    "nmp_scalar": [(1.8, 0.25), (1.0, 1.5), (1.5, 0.8)],
    "poly_cascade": [(1.5, 0.25), (1.0, 1.5), (1.2, 0.7)],
}


def circle(r, n=61, phase=0.037):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False) + phase
    return np.column_stack([r * np.cos(th), -r * np.sin(th)])


def names(g):
    return g.meta["states"] + g.meta["inputs"]


def model_field(name):
    """(f, h) of the model file as numpy functions of (x, u, w), from sympy directly."""
    mod = model_module(name)
    args = [mod.states, mod.inputs, mod.exo_states]
    f = sp.lambdify(args, [sp.sympify(e).xreplace(mod.params) for e in mod.f], "numpy")
    h = sp.lambdify(args, [sp.sympify(e).xreplace(mod.params) for e in mod.h], "numpy")
    return mod, f, h


def exo_flow(w, om, t):
    """w(t) from w(0) = w under w' = (Omega w2, -Omega w1)."""
    c, s = np.cos(om * t), np.sin(om * t)
    return np.column_stack([c * w[:, 0] + s * w[:, 1], -s * w[:, 0] + c * w[:, 1]])


@pytest.mark.parametrize("name", NEW)
def test_derived_and_generated(gen, name):
    g = gen(name)
    assert g.meta["formulations"]["general"]["sigma_vars"] == names(g)
    assert set(reference(name, np.zeros((1, 2)), np.ones((1, 1)))) == set(names(g))


@pytest.mark.parametrize("name", ["pendulum", "linear_mimo", *NEW])
def test_reference_solves_the_model_equations(name):
    """Independently of regsym: along the exosystem flow, d/dt pi(w(t)) = f(pi, c, w)
    (4th-order central difference in t) and h(pi, w) = 0, at random points and Omega."""
    mod, f, h = model_field(name)
    state_names = [str(x) for x in mod.states]
    input_names = [str(x) for x in mod.inputs]
    rng = np.random.default_rng(3)
    w = rng.uniform(-1.5, 1.5, (40, 2))
    om = rng.uniform(0.25, 1.5, (40, 1))
    ref = reference(name, w, om)
    assert set(ref) == set(state_names + input_names)
    X = np.array([ref[k] for k in state_names])
    U = np.array([ref[k] for k in input_names])
    dt = 1e-3
    at = lambda t: np.array([reference(name, exo_flow(w, om[:, 0], t), om)[k] for k in state_names])  # noqa: E731
    dX = (-at(2 * dt) + 8 * at(dt) - 8 * at(-dt) + at(-2 * dt)) / (12 * dt)
    F = np.array([np.broadcast_to(v, (len(w),)) for v in f(X, U, w.T)])
    H = np.array([np.broadcast_to(v, (len(w),)) for v in h(X, U, w.T)])
    assert np.abs(dX - F).max() < 1e-9
    assert np.abs(H).max() < 1e-12


@pytest.mark.parametrize("name", NEW)
@pytest.mark.parametrize("om", [0.25, 1.5])
def test_trim_equals_reference(gen, name, om):
    g = gen(name)
    t = trim(g, {"Omega": om})
    ref = reference(name, np.zeros((1, 2)), np.array([[om]]))
    assert t["feasible"] is True
    for k in names(g):
        assert t[k] == pytest.approx(float(ref[k][0]), abs=1e-12), k
    assert any(abs(t[k]) > 0.1 for k in names(g))  # the trim is not the origin


@pytest.mark.parametrize("name,radius,om", [(n, r, o) for n in NEW for r, o in ORBITS[n]])
def test_orbit_collocation_equals_reference(gen, name, radius, om):
    g = gen(name)
    sol = solve_orbit(g, radius=radius, mu={"Omega": om})
    w = circle(radius)
    mu = np.full((len(w), 1), om)
    ss = steady_state(sol, w, mu)
    ref = reference(name, w, mu)
    assert ss["valid"].all() and ss["feasible"].all()
    err = {k: float(np.abs(ss[k] - ref[k]).max()) for k in names(g)}
    assert max(err.values()) < 1e-9, err
    # the references are not nearly constant on the orbit: the check has teeth
    assert all(np.ptp(ref[k]) > 0.05 for k in names(g))


def test_nmp_steady_state_is_the_repelling_bounded_solution():
    """nmp_scalar's zero dynamics are unstable: with x1, x2 on the steady state, z' = f_z
    integrated forward from the exact pi_z perturbed by 1e-6 departs like 1e-6 exp(a_z t)."""
    mod, f, _ = model_field("nmp_scalar")
    a_z = float(mod.params[next(p for p in mod.params if str(p) == "a_z")])
    om, R, T = 0.8, 1.5, 12.0
    w0, mu = np.array([[R, 0.0]]), np.array([[om]])

    def on_orbit(t):
        return reference("nmp_scalar", exo_flow(w0, np.array([om]), t), mu)

    def rhs(t, z):
        r = on_orbit(t)
        return [np.ravel(f([r["x1"][0], r["x2"][0], z[0]], [r["u_f"][0]], exo_flow(w0, np.array([om]), t)[0]))[2]]

    for dz in (0.0, 1e-6):
        zT = solve_ivp(rhs, (0, T), [on_orbit(0)["z"][0] + dz], rtol=1e-12, atol=1e-14, method="DOP853").y[0, -1]
        dev = zT - on_orbit(T)["z"][0]
        if dz == 0.0:
            assert abs(dev) < 1e-6  # integration error only (amplified by exp(a_z T) = 403)
        else:
            assert dev == pytest.approx(dz * np.exp(a_z * T), rel=1e-3)
