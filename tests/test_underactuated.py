"""The underactuated plant (models/underactuated.py, issue 11, findings 5 and 6): a steady
state that is a one-parameter family (psi up to a function of |w|^2) and exists only on
orbits of radius below a_t / Omega^2. Its reference (tests/references.py) is checked here
against the model file's equations (sympy, lambdified: no regsym)."""

import numpy as np
import pytest
import torch
from references import reference, underactuated_family, underactuated_limit
from test_new_plants import exo_flow, model_field

NAME = "underactuated"


def residual_of(member, w, om):
    """max |d/dt pi(w(t)) - f(pi, c, w)| (4th-order central difference) and max |h|."""
    mod, f, h = model_field(NAME)
    sn, un = [str(x) for x in mod.states], [str(x) for x in mod.inputs]
    ref = member(w, om)
    X, U = np.array([ref[k] for k in sn]), np.array([ref[k] for k in un])
    dt = 1e-3
    at = lambda t: np.array([member(exo_flow(w, om[:, 0], t), om)[k] for k in sn])  # noqa: E731
    dX = (-at(2 * dt) + 8 * at(dt) - 8 * at(-dt) + at(-2 * dt)) / (12 * dt)
    F = np.array([np.broadcast_to(v, (len(w),)) for v in f(X, U, w.T)])
    return np.abs(dX - F).max(), np.abs(np.array(h(X, U, w.T))).max()


@pytest.mark.parametrize("C", [lambda r2: 0 * r2, lambda r2: 0.3 + np.sin(2 * r2)])
def test_every_member_of_the_family_solves_the_equations(C):
    rng = np.random.default_rng(5)
    om = rng.uniform(0.5, 1.5, (40, 1))
    w = rng.uniform(-1, 1, (40, 2)) * (0.6 * underactuated_limit(om))[:, None] / np.sqrt(2)
    df, dh = residual_of(lambda w, om: underactuated_family(w, om, C), w, om)
    assert df < 1e-9 and dh < 1e-12
    # the members differ (not unique) in psi only
    a, b = underactuated_family(w, om), underactuated_family(w, om, C)
    assert all(np.array_equal(a[k], b[k]) for k in ("x1", "x2", "phi", "u_phi"))


def test_minimum_norm_member_has_zero_mean_on_circles():
    th = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    for r, om in [(1.0, 1.0), (0.8, 1.5), (1.5, 0.5)]:
        w = np.column_stack([r * np.cos(th), -r * np.sin(th)])
        psi = reference(NAME, w, np.full((len(w), 1), om))["psi"]
        assert abs(psi.mean()) < 1e-12 and np.abs(psi).max() > 0.1


def test_no_steady_state_beyond_the_limit():
    om = np.array([[0.5], [1.0], [1.5]])
    assert np.allclose(underactuated_limit(om), [8.0, 2.0, 2.0 / 2.25])
    ref = reference(NAME, np.array([[0.0, 0.9], [2.01, 0.0], [0.5, 0.8]]), om)
    # the third point has |w1| = 0.5 < 0.89, but its orbit (radius 0.94) passes beyond the limit
    assert np.isnan(ref["phi"][1:]).all() and not np.isnan(ref["phi"][0])


# --- the solvers on it: refuse by default, the minimum-norm member with --anchor min-norm ----------

import warnings  # noqa: E402

import regsym.cli.main as cli  # noqa: E402
from regsym.errors import NumericalError  # noqa: E402
from regsym.solution.baseline.orbit import solve_orbit  # noqa: E402
from regsym.solution.baseline.taylor import solve_taylor  # noqa: E402
from regsym.solution.protocol import steady_state  # noqa: E402
from regsym.solution.solvability import NotUnique  # noqa: E402
from regsym.solution.steady import trim  # noqa: E402

NAMES = ["x1", "x2", "phi", "psi", "u_phi"]


def circle(r, n=40):
    th = 2 * np.pi * (np.arange(n) + 0.3) / n
    return np.column_stack([r * np.cos(th), -r * np.sin(th)])


def max_err(ss, w, om):
    ref = reference(NAME, w, np.full((len(w), 1), om))
    return max(float(np.max(np.abs(ss[k] - ref[k]))) for k in NAMES)


def test_trim_refuses_the_continuum_and_anchors_the_minimum_norm_trim(gen):
    g = gen(NAME)
    with pytest.raises(NotUnique, match=r'not unique: 1-dimensional null space in pi_psi .*the anchor "min-norm"'):
        trim(g, {"Omega": 1.0})
    t = trim(g, {"Omega": 1.0}, anchor="min-norm")
    assert t["null_dim"] == 1 and all(t[k] == 0.0 for k in NAMES)  # every trim has psi free: least norm psi = 0


def test_every_solver_refuses_by_default_naming_the_null_space_and_the_option(gen, capsys):
    for args in (
        ["trim", NAME],
        ["baseline", NAME, "--method", "orbit", "--radius", "1", "--set", "Omega=1"],
        ["baseline", NAME, "--method", "disc", "--radius", "1", "--set", "Omega=1"],
        ["baseline", NAME, "--method", "taylor", "--set", "Omega=1"],
        ["train", NAME, "--epochs", "1"],
    ):
        code = cli.main([*args, "--out", "/nonexistent/never-written"] if args[0] != "trim" else args)
        err = capsys.readouterr().err
        assert code == 3 and "steady state not unique: 1-dimensional null space in pi_psi" in err, (args, err)
        assert "--anchor min-norm" in err and "Traceback" not in err


def test_orbit_min_norm_member_equals_the_reference(gen):
    g = gen(NAME)
    sol = solve_orbit(g, radius=1.0, mu={"Omega": 1.0}, anchor="min-norm")
    assert sol.metrics["null_dim"] == 1 and sol.metrics["null_unknowns"] == ["pi_psi"]
    w = circle(1.0)
    assert max_err(steady_state(sol, w, np.ones((len(w), 1))), w, 1.0) < 1e-9


def test_orbit_beyond_the_existence_limit_is_no_steady_state(gen):
    """Omega = 1.5: a steady state only for r < 2/2.25 = 0.89; the plant has no input bounds, so the
    message speaks of the steady state ending, not of an input leaving its bounds."""
    with pytest.raises(NumericalError, match="no steady state found on the orbit r = 1.*existence limit"):
        solve_orbit(gen(NAME), radius=1.0, mu={"Omega": 1.5}, anchor="min-norm")


def test_taylor_min_norm_and_existence_apart_from_feasibility(gen, tmp_path, capsys):
    """Taylor with --anchor min-norm: the series of the minimum-norm member (every even degree's
    operator singular in psi only); at Omega = 1.5 beyond the existence limit 0.89 its points are
    valid: false with a 'no steady state reached' reason, and eval reports feasibility as unknown
    there, not as 'infeasible' (the plant has no input bounds); inside, valid and feasible."""
    g = gen(NAME)
    sol = solve_taylor(g, order=9, mu={"Omega": 1.0}, radius=1.0, anchor="min-norm")
    assert sol.metrics["null_dims"] == {2: 1, 4: 1, 6: 1, 8: 1, 10: 1}
    w = circle(0.5)
    ss = steady_state(sol, w, np.ones((len(w), 1)))
    assert ss["valid"].all() and max_err(ss, w, 1.0) < 1e-7
    out = tmp_path / "tay"
    code = cli.main(
        [
            "baseline",
            NAME,
            "--method",
            "taylor",
            "--order",
            "7",
            "--set",
            "Omega=1.5",
            "--radius",
            "1.5",
            "--anchor",
            "min-norm",
            "--out",
            str(out),
        ]
    )
    assert code == 0 and "regsym: warning: Taylor series of order 7" in capsys.readouterr().err
    pts = tmp_path / "pts.csv"
    pts.write_text("w1,w2,Omega\n0.2,0.1,1.5\n0.0,1.2,1.5\n1.4,0.0,1.5\n")
    capsys.readouterr()
    assert cli.main(["eval", str(out), "--points", str(pts), "--json"]) == 0
    inside, beyond, far = __import__("json").loads(capsys.readouterr().out)["points"]
    assert underactuated_limit(np.array([[1.5]]))[0] < 1.2
    assert inside["valid"] and inside["feasible"] is True and "reason" not in inside
    assert abs(inside["psi"] - reference(NAME, np.array([[0.2, 0.1]]), np.array([[1.5]]))["psi"][0]) < 1e-6
    for p in (beyond, far):  # no steady state on their orbits (radius 1.2, 1.4 > 0.89)
        assert p["valid"] is False and p["feasible"] is None and p["psi"] is None
        assert p["reason"].startswith("no steady state reached") and "infeasib" not in p["reason"]


def test_min_norm_member_of_another_family_member_start_is_still_the_minimum(gen):
    """The anchor is a rule, not the start: the projection moves a trim with psi = 0.7 back to 0."""
    from regsym.solution.solvability import anchored

    g = gen(NAME)
    t = trim(g, {"Omega": 1.0}, anchor="min-norm")
    x = np.array([t[n] for n in g.formulation(None)["sigma"]]) + np.array([0, 0, 0, 0.7, 0])
    J = np.zeros((5, 5))
    J[[0, 1, 2, 4], [0, 1, 2, 4]] = 1.0  # a Jacobian with the same null space (psi)
    y, info = anchored(lambda z: z, lambda z: J, x, "min-norm", "test", ["a", "b", "c", "pi_psi", "e"])
    assert info["null_unknowns"] == ["pi_psi"] and abs(y[3]) < 1e-15
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(NotUnique, match="null space in pi_psi"):
            anchored(lambda z: z, lambda z: J, x, "refuse", "test", ["a", "b", "c", "pi_psi", "e"])


@pytest.mark.slow
def test_pinn_with_min_norm_anchor_is_projected_on_the_minimum_norm_member(gen):
    """train with validation.anchor = "min-norm": the trim's null space (psi) is recorded and the
    network's psi is evaluated with zero mean on every orbit (the minimum-norm member's condition:
    this test's own 97-point mean), the other outputs untouched. (By default train refuses: above.)"""
    from seeded import seeded_train

    from regsym.solution.pinn.config import load_config

    cfg = load_config(
        None,
        **{
            "network.features": 60,
            "sampling.n_samples": 300,
            "optim.method": "features",
            "optim.feature_iterations": 2,
            "validation.enabled": False,
            "validation.anchor": "min-norm",
        },
    )
    sol = seeded_train(gen(NAME), cfg)
    assert sol.anchor == "min-norm" and sol.config["anchor"]["unknowns"] == ["pi_psi"]
    k = gen(NAME).formulation(sol.formulation)["sigma"].index("pi_psi")
    th = 2 * np.pi * (np.arange(97) + 0.1) / 97
    for r, om in [(0.4, 0.7), (1.0, 1.2)]:
        w = np.column_stack([r * np.cos(th), -r * np.sin(th)])
        mu = np.full((len(w), 1), om)
        s, d1, d2 = sol.jet(w, mu)
        raw = [a.numpy() for a in sol._net_jet(torch.as_tensor(w), torch.as_tensor(mu))]
        assert abs(s[:, k].mean()) < 1e-8
        assert np.allclose(s[:, k], raw[0][:, k] - raw[0][:, k].mean(), atol=1e-8)
        others = [i for i in range(s.shape[1]) if i != k]
        assert np.array_equal(s[:, others], raw[0][:, others])
        assert np.array_equal(d1, raw[1]) and np.array_equal(d2, raw[2])


def test_pinn_validity_beyond_the_existence_limit_is_no_steady_state_not_infeasibility(gen):
    """A PINN is valid only where its error map (orbit collocation at each node) has a reference.
    Beyond the limit (Omega = 1.5: r < 0.89) collocation finds none, so the map's node is empty and
    points there are not valid, with a 'no steady state reached' reason (the plant has no input
    bounds: nothing is infeasible). The map's other nodes are stand-ins: only its holes matter."""
    from regsym.solution.accuracy import reference_on_orbit
    from regsym.solution.pinn.solution import PINNSolution

    g = gen(NAME)
    radii, oms = [0.0, 0.5, 1.0, 1.5], [0.5, 1.0, 1.5]
    worst = []
    for r in radii:
        row = []
        for om in oms:
            try:
                if r > 0 and r < underactuated_limit(np.array([[om]]))[0] - 0.2:
                    row.append(1e-6)  # exists: not solved here (the other tests do)
                    continue
                reference_on_orbit(g, "general", r, np.array([om]), 8, anchor="min-norm")
                row.append(1e-6)
            except NumericalError as exc:
                assert "no steady state found" in str(exc) and r > underactuated_limit(np.array([[om]]))[0]
                row.append(None)
        worst.append(row)
    assert [row[2] for row in worst] == [1e-6, 1e-6, None, None]  # Omega = 1.5: r = 1, 1.5 beyond 0.89
    sol = PINNSolution(
        gen=g,
        formulation="general",
        arrays={"radius": np.array(1.5), "mu_lo": np.array([0.5]), "mu_hi": np.array([1.5])},
        metrics={"error_map": {"radii": radii, "mu_axes": [oms], "worst": worst, "safety": 3.0}},
    )
    sol.estimator = "map"  # a map without a network: the orbit check has nothing to evaluate
    w = np.array([[0.3, 0.0], [1.2, 0.0]])
    mu = np.array([[1.0], [1.5]])
    assert sol.valid(w, mu).tolist() == [True, False]
    reason = sol.invalid_reason(w, mu)
    assert reason[0] == "" and reason[1].startswith("no steady state reached") and "infeasib" not in reason[1]


def test_lqr_on_the_free_wheel_is_a_clear_numerical_error(gen):
    """simulate's stabilizer: psi is a mode no input moves (an eigenvalue 0 of A, uncontrollable),
    so no LQR gain stabilizes the linearisation: a NumericalError saying so, not scipy's traceback."""
    from regsym.closed_loop.simulate import lqr_gain

    with pytest.raises(NumericalError, match="LQR: no stabilizing gain .* not stabilizable"):
        lqr_gain(gen(NAME), {"Omega": 1.0})
