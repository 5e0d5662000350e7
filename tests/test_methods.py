"""One solver interface: the method table, its option checks, the Solution's declared region and
the jet in torch or numpy, against the solve functions and the pendulum's closed form."""

import numpy as np
import pytest
import torch
from references import reference

from regsym.errors import OptionError
from regsym.solution.baseline.disc import solve_disc
from regsym.solution.baseline.methods import METHODS, BoundedOrbit, Disc, Orbit, Taylor, method
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.baseline.torus import solve_torus
from regsym.solution.protocol import steady_state
from regsym.solution.steady import orbit_phase, orbit_w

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
        "torus": solve_torus(g, radii=[1.0], mu=MU),  # one tone: the orbit's collocation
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
    for name, tol in (("orbit", 1e-9), ("disc", 1e-9), ("torus", 1e-9), ("taylor", 1e-2)):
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
        assert reg.on_orbit is (name in ("orbit", "torus"))
        w, mu = sol.reference_points()
        r = np.hypot(w[:, 0], w[:, 1])
        assert sol.in_domain(w, mu).all() and np.allclose(mu, MU["Omega"])
        if name in ("orbit", "torus"):
            assert np.allclose(r, 1.0)
        else:  # circles from the trim out to the disc's edge
            assert r.min() == 0.0 and np.isclose(r.max(), 1.0) and len(np.unique(np.round(r, 9))) == 13
        assert sol.training_points() is None


def test_the_jet_in_torch_is_the_derivative_along_the_flow_and_numpy_gives_numpy(pendulum_solutions):
    """Each kind's jet, computed in torch: d1 and d2 are the first and second time derivatives of
    sigma along the exosystem's orbit (central differences of sigma itself, an independent check
    of the torch code); torch in gives float64 tensors, numpy in gives numpy."""
    _, sols = pendulum_solutions
    om, h = MU["Omega"], 1e-3
    t = np.array([0.3, 1.7, 4.0])
    for name, sol in sols.items():
        r = 1.0 if name in ("orbit", "torus") else 0.6
        at = lambda s, r=r: torch.as_tensor(orbit_w(r, om * (t + s)))  # noqa: E731
        mu = torch.full((len(t), 1), om, dtype=torch.float64)
        sig, d1, d2 = sol.jet(at(0.0), mu)
        assert all(isinstance(x, torch.Tensor) and x.dtype == torch.float64 for x in (sig, d1, d2)), name
        plus, minus = sol.jet(at(h), mu)[0], sol.jet(at(-h), mu)[0]
        assert torch.allclose(d1, (plus - minus) / (2 * h), atol=1e-5), name
        assert torch.allclose(d2, (plus - 2 * sig + minus) / h**2, atol=1e-4), name
        as_np = sol.jet(at(0.0).numpy(), mu.numpy())
        assert all(isinstance(a, np.ndarray) for a in as_np), name
        assert np.array_equal(as_np[0], sig.numpy()), name


def test_a_bounded_trajectory_clips_each_bounded_unknown_on_its_own_sides(pendulum_solutions):
    """The bounded Solution's jet clips an unknown with a lower bound only, one with an upper bound
    only, leaves one bounded on neither side alone; derivatives are 0 where clipped."""
    from regsym.solution.baseline.bounded import BoundedOrbitSolution

    g, sols = pendulum_solutions
    orbit = sols["orbit"]
    names = g.formulation("general")["sigma_vars"]
    w = orbit_w(1.0, np.linspace(0, 2 * np.pi, 40, endpoint=False))
    mu = np.full((len(w), 1), MU["Omega"])
    s, d1, d2 = orbit.jet(w, mu)
    lo = float(np.median(s[:, 0]))  # clips about half the phases from below
    hi = float(np.median(s[:, 1]))  # and from above
    bounds = {names[0]: (lo, None), names[1]: (None, hi), names[2]: (None, None)}
    bounded = BoundedOrbitSolution(
        gen=g, formulation="general", arrays=orbit.arrays, config={**orbit.config, "bounds": bounds}
    )
    bs, b1, b2 = bounded.jet(w, mu)
    assert np.array_equal(bs[:, 0], np.maximum(s[:, 0], lo)) and np.array_equal(bs[:, 1], np.minimum(s[:, 1], hi))
    assert np.array_equal(bs[:, 2], s[:, 2]) and np.array_equal(b1[:, 2], d1[:, 2])
    low, high = s[:, 0] < lo, s[:, 1] > hi
    assert 0 < low.sum() < len(w) and 0 < high.sum() < len(w)
    assert np.all(b1[low, 0] == 0) and np.all(b2[high, 1] == 0)
    assert np.array_equal(b1[~low, 0], d1[~low, 0]) and np.array_equal(b2[~high, 1], d2[~high, 1])


def test_orbit_phase_inverts_orbit_w_in_numpy_and_torch():
    th = np.linspace(-3.0, 3.0, 13)
    assert np.allclose(orbit_phase(orbit_w(2.0, th)), th, atol=1e-14)
    t = orbit_phase(orbit_w(torch.tensor(2.0, dtype=torch.float64), torch.as_tensor(th)))
    assert isinstance(t, torch.Tensor) and np.allclose(t.numpy(), th, atol=1e-14)
