"""One solver interface: the method table, its option checks, the Solution's declared region and
the jet in torch or numpy, against the solve functions and the pendulum's closed form."""

import numpy as np
import pytest
import torch
from references import reference

from regsym.baseline.disc import solve_disc
from regsym.baseline.methods import METHODS, BoundedOrbit, Disc, Orbit, Taylor, method
from regsym.baseline.orbit import solve_orbit
from regsym.baseline.taylor import solve_taylor
from regsym.errors import OptionError
from regsym.solution import steady_state
from regsym.steady import orbit_phase, orbit_w

MU = {"Omega": 0.8}


@pytest.fixture(scope="module")
def pendulum_solutions(gen):
    g = gen("pendulum")
    return g, {name: method(name).solve(g, MU, radius=1.0) for name in METHODS}


def test_every_method_solves_through_the_table_as_its_solve_function_does(pendulum_solutions):
    g, sols = pendulum_solutions
    direct = {
        "taylor": solve_taylor(g, order=7, mu=MU, radius=1.0),
        "orbit": solve_orbit(g, radius=1.0, mu=MU),
        "disc": solve_disc(g, radius=1.0, mu=MU),
    }
    assert set(sols) == set(direct)
    for name, sol in sols.items():
        assert sol.kind == name
        for k, a in direct[name].arrays.items():
            assert np.array_equal(sol.arrays[k], a), (name, k)
        assert method(name).failure(sol) is None
        assert isinstance(method(name).summary(sol), dict) and method(name).summary(sol)
    # each against the closed form on the orbit the three share (Taylor to its truncation)
    w = orbit_w(1.0, np.linspace(0, 2 * np.pi, 50, endpoint=False))
    mu = np.full((len(w), 1), MU["Omega"])
    ref = reference("pendulum", w, mu)
    for name, tol in (("orbit", 1e-9), ("disc", 1e-9), ("taylor", 1e-2)):
        ss = steady_state(sols[name], w, mu)
        assert max(np.abs(ss[n] - ref[n]).max() for n in ref) < tol, name


def test_method_options_are_checked_against_the_method():
    assert method("taylor", order=9) == Taylor(9)
    assert method("orbit", solver="ipopt") == Orbit("ipopt")
    assert method("disc") == Disc("newton")
    assert method("orbit", solver="ipopt", bounded=True) == BoundedOrbit()
    bad = [
        (dict(name="spline"), "method", "unknown method"),
        (dict(name="orbit", order=5), "order", "Taylor series' option"),
        (dict(name="taylor", solver="ipopt"), "solver", "orbit or disc"),
        (dict(name="orbit", solver="lbfgs"), "solver", "unknown solver"),
        (dict(name="disc", solver="ipopt", bounded=True), "bounded", "only with the orbit method"),
        (dict(name="orbit", bounded=True), "bounded", "needs the ipopt solver"),
    ]
    for kwargs, option, needle in bad:
        with pytest.raises(OptionError, match=needle) as exc:
            method(**kwargs)
        assert exc.value.option == option


def test_a_collocation_without_a_radius_is_refused_before_solving(gen):
    for name in ("orbit", "disc"):
        with pytest.raises(OptionError, match=f"required for the {name} method") as exc:
            method(name).solve(gen("pendulum"), MU)
        assert exc.value.option == "radius"


def test_each_kind_declares_its_region_and_its_reference_points_lie_in_it(pendulum_solutions):
    _, sols = pendulum_solutions
    for name, sol in sols.items():
        reg = sol.region()
        assert reg.radius == 1.0 and reg.single_mu and reg.mu_lo.tolist() == [MU["Omega"]]
        assert reg.on_orbit is (name == "orbit")
        w, mu = sol.reference_points()
        r = np.hypot(w[:, 0], w[:, 1])
        assert sol.in_domain(w, mu).all() and np.allclose(mu, MU["Omega"])
        if name == "orbit":
            assert np.allclose(r, 1.0)
        else:  # circles from the trim out to the disc's edge
            assert r.min() == 0.0 and np.isclose(r.max(), 1.0) and len(np.unique(np.round(r, 9))) == 13
        assert sol.training_points() is None


def test_the_jet_gives_torch_for_torch_and_numpy_for_numpy(pendulum_solutions):
    _, sols = pendulum_solutions
    w = orbit_w(np.array([0.3, 0.7, 1.0]), np.array([0.1, 2.0, -2.5]))
    mu = np.full((3, 1), MU["Omega"])
    for name, sol in sols.items():
        as_np = sol.jet(w, mu)
        as_t = sol.jet(torch.as_tensor(w), torch.as_tensor(mu))
        assert all(isinstance(a, np.ndarray) for a in as_np), name
        assert all(isinstance(t, torch.Tensor) and t.dtype == torch.float64 for t in as_t), name
        for a, t in zip(as_np, as_t):
            assert np.array_equal(a, t.numpy()), name


def test_orbit_phase_inverts_orbit_w_in_numpy_and_torch():
    th = np.linspace(-3.0, 3.0, 13)
    assert np.allclose(orbit_phase(orbit_w(2.0, th)), th, atol=1e-14)
    t = orbit_phase(orbit_w(torch.tensor(2.0, dtype=torch.float64), torch.as_tensor(th)))
    assert isinstance(t, torch.Tensor) and np.allclose(t.numpy(), th, atol=1e-14)
