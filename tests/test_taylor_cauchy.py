"""The Taylor series on plants whose residual is singular at a complex w near 0 (the ball and
beam's 1 / (M r^2 + J + J_b), maglev's 1 / x^2), and a series that cannot call itself valid
where its own residual says it is wrong.

References, none from regsym: maglev's closed form and its sympy series, the ball and beam's
own recursion (tests/references.py), and orbit collocation checked against the model file's
equations along the exosystem's flow."""

import warnings

import numpy as np
import pytest
import sympy as sp
from references import ball_beam_series, maglev_series, model_module, reference

import regsym.solution.baseline.taylor as taylor
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.protocol import steady_state


def circle(r, n=40, phase=0.11):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False) + phase
    return np.column_stack([r * np.cos(th), r * np.sin(th)])


def solve(g, order, om, radius):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return taylor.solve_taylor(g, order=order, mu={"Omega": om}, radius=radius)


def unknowns(g):
    return g.meta["states"] + g.meta["inputs"]


def check_coefficients(sol, g, ref, order):
    """Every unknown's coefficients of every degree <= order against the reference's."""
    names = g.meta["formulations"]["general"]["sigma_vars"]
    for d in range(order + 1):
        got = sol.arrays[f"sig_{d}"]
        for k, name in enumerate(names):
            want = ref[name, d]
            assert np.allclose(got[k], want, rtol=1e-9, atol=1e-11), (name, d, got[k], want)


@pytest.mark.parametrize("order, om", [(7, 1.5), (9, 1.0)])
def test_maglev_series_degree_by_degree_and_on_the_disc(gen, order, om):
    g = gen("maglev")
    sol = solve(g, order, om, 0.5)
    check_coefficients(sol, g, maglev_series(om, order), order)
    for r in (0.05, 0.2, 0.5):
        w = circle(r)
        mu = np.full((len(w), 1), om)
        got, want = steady_state(sol, w, mu), reference("maglev", w, mu)
        err = max(np.max(np.abs(got[n] - want[n]) / np.maximum(1, np.abs(want[n]))) for n in unknowns(g))
        assert err < 1e-7 and got["valid"].all(), (r, err)
        est = sol.error_estimate(w, mu)
        assert est is not None and np.all(est < 1e-6)
    assert max(sol.metrics["residual_on_circles"][str(order)].values()) < 1e-6


@pytest.mark.parametrize("om", [1.0, 1.5])
def test_ball_beam_series_degree_by_degree(gen, om):
    g = gen("ball_beam")
    sol = solve(g, 7, om, 0.4)
    check_coefficients(sol, g, ball_beam_series(om, 7), 7)


def test_ball_beam_orbit_collocation_solves_the_model_file_equations(gen):
    """Independently of regsym's derivation: along the exosystem flow, d/dt pi(w(t)) = f(pi, c, w)
    (4th-order central differences in t, the model file's f lambdified by sympy) and r_b = w1."""
    mod = model_module("ball_beam")
    f = sp.lambdify([mod.states, mod.inputs, mod.exo_states], [sp.sympify(e).xreplace(mod.params) for e in mod.f])
    g = gen("ball_beam")
    om, r = 1.5, 0.4
    sol = solve_orbit(g, mu={"Omega": om}, radius=r)
    t0, dt = np.linspace(0, 2 * np.pi / om, 17)[:-1], 1e-3

    def at(t):
        w = np.column_stack([r * np.cos(om * t), -r * np.sin(om * t)])  # w' = (Omega w2, -Omega w1)
        ss = steady_state(sol, w, np.full((len(w), 1), om))
        return w, np.array([ss[n] for n in g.meta["states"]]), np.array([ss[n] for n in g.meta["inputs"]])

    w, x, u = at(t0)
    xs = [at(t0 + k * dt)[1] for k in (-2, -1, 1, 2)]
    dxdt = (xs[0] - 8 * xs[1] + 8 * xs[2] - xs[3]) / (12 * dt)
    rhs = np.array(f(list(x), list(u), [w[:, 0], w[:, 1]]), dtype=float)
    assert np.max(np.abs(dxdt - rhs)) < 1e-8
    assert np.max(np.abs(x[0] - w[:, 0])) < 1e-12


@pytest.mark.parametrize("order, om", [(9, 1.0), (5, 1.5)])
def test_ball_beam_series_against_orbit_collocation(gen, order, om):
    """Every state and the torque on circles up to the disc's radius (the torque was off by
    8.6e-5 at |w| = 0.2 while the series called itself valid)."""
    g = gen("ball_beam")
    sol = solve(g, order, om, 0.4)
    for r in (0.05, 0.2, 0.4):
        ref = solve_orbit(g, mu={"Omega": om}, radius=r)
        w = circle(r)
        mu = np.full((len(w), 1), om)
        got, want = steady_state(sol, w, mu), steady_state(ref, w, mu)
        err = max(np.max(np.abs(got[n] - want[n])) for n in unknowns(g))
        est = sol.error_estimate(w, mu)
        assert est is not None
        assert err < 1e-4, (r, err)
        if got["valid"].all():  # where it says valid, its estimate holds (a factor 10 for a neglected degree)
            assert err <= 10 * max(float(np.max(est)), 1e-12), (r, err, np.max(est))


def test_circle_shrinks_inside_the_residuals_pole(gen):
    """Radius 1 puts the ball and beam's poles (|w1| = 0.632 on the imaginary axis) inside the
    first circle: the series must be the one computed on the radius-0.4 disc, whose circle is clear."""
    g = gen("ball_beam")
    wide, narrow = solve(g, 7, 1.0, 1.0), solve(g, 7, 1.0, 0.4)
    assert wide.metrics["cauchy_radius"] < 0.632 <= 1.0 and narrow.metrics["cauchy_radius"] == 0.4
    rho = wide.metrics["cauchy_radius"]
    for d in range(8):  # to the Cauchy integral's round-off floor, 1e-13 / rho^d (a pole inside adds O(1))
        assert np.allclose(wide.arrays[f"sig_{d}"], narrow.arrays[f"sig_{d}"], rtol=1e-8, atol=1e-13 / rho**d), d


def _wrong_everywhere(g, order, om, radius, monkeypatch):
    """The series as it was computed before the circle was checked (always |t| = 1): every degree
    alike wrong, so the difference of its degrees (the truncation estimate) stays small."""
    monkeypatch.setattr(
        taylor, "_homogeneous_part", lambda gg, d, n, rho: (taylor._cauchy_coefficient(gg, d, n, 1.0)[0], 1.0)
    )
    sol = solve(g, order, om, radius)
    monkeypatch.undo()
    return sol


@pytest.mark.parametrize("model, order, om, radius", [("ball_beam", 9, 1.0, 0.4), ("maglev", 7, 1.5, 0.5)])
def test_a_series_its_residual_contradicts_has_no_valid_point(gen, monkeypatch, model, order, om, radius):
    g = gen(model)
    sol = _wrong_everywhere(g, order, om, radius, monkeypatch)
    for r in (0.05, 0.2, radius):
        w = circle(r, n=12)
        mu = np.full((len(w), 1), om)
        trunc, implied = sol._estimates(w, mu)
        assert np.all(implied > 10 * trunc)  # the planted defect: its degrees agree, its residual does not
        assert not sol.valid(w, mu).any(), r
        reasons = sol.invalid_reason(w, mu)
        assert all(("contradicts itself" in x) or ("stop decaying" in x) for x in reasons), reasons[0]
    assert sol.metrics["valid_radius"] < 0.01


def test_a_planted_degree_defect_is_seen_by_the_residual(gen):
    """The defect the ball and beam showed, planted in a right series: 0.0483 (w1^3 - w1 w2^2) added
    to the torque's degree 3 (and its jets). Its degrees above 3 are untouched, so the truncation
    estimate cannot see it; the residual must."""
    g = gen("ball_beam")
    sol = solve(g, 9, 1.0, 0.4)
    k = g.meta["formulations"]["general"]["sigma_vars"].index("tau")
    L = taylor.lie_matrix(3, 1.0)
    bump = np.array([0.0483, 0.0, -0.0483, 0.0])
    for name, op in (("sig_3", np.eye(4)), ("d1_3", L), ("d2_3", L @ L)):
        sol.arrays[name] = sol.arrays[name].copy()
        sol.arrays[name][k] += op @ bump
    for r in (0.05, 0.2):
        w = circle(r, n=12)
        mu = np.full((len(w), 1), 1.0)
        assert not sol.valid(w, mu).any()
        est = sol.error_estimate(w, mu)
        assert est is not None and np.max(est) > 0.1 * 0.0483 * r**3  # a lower bound of the error: within 10x


def test_the_valid_radius_the_warning_states_is_what_eval_applies(gen):
    """maglev at radius 1.2: the orbit |w| = 1 passes x_m = 0 (w1 = -1), where the plant's force
    1 / x_m^2 is singular and the series' residual there contradicts its estimate: the warning names
    a valid radius just inside it (0.99; 0.912 before 2026-12-24, where a linear unknown's round-off
    in its high degrees crossed the decay test's floor) and no point beyond it is valid."""
    g = gen("maglev")
    with pytest.warns(taylor.SeriesWarning, match="marked invalid") as rec:
        sol = taylor.solve_taylor(g, order=9, mu={"Omega": 1.0}, radius=1.2)
    vr = sol.metrics["valid_radius"]
    assert 0.5 < vr < 1.0 and f"{vr:.3g}" in str(rec[0].message)
    w_in, w_out = circle(0.98 * vr), circle(min(1.2, 1.02 * vr) + 1e-3)
    mu = np.ones((len(w_in), 1))
    assert sol.valid(w_in, mu).all() and not sol.valid(w_out, mu).any()


def test_simulate_an_exploding_feedforward_is_a_diverged_run(gen, monkeypatch, tmp_path, capsys):
    """The planted maglev series (answers off by 1e25) simulated anyway: the loop diverges at
    t = 0, exit 3 with the reason, never a traceback (np.stack of no samples)."""
    import regsym.cli.main as cli

    sol = _wrong_everywhere(gen("maglev"), 7, 1.5, 0.5, monkeypatch)
    folder = sol.save(tmp_path / "tay")
    args = ["simulate", folder, "--set", "w1=0.1", "--set", "Omega=1.5", "--T", "1", "--allow-invalid"]
    code = cli.main([str(a) for a in [*args, "--out", tmp_path / "s"]])
    out, err = capsys.readouterr()
    assert code == 3 and "Traceback" not in out + err, err
    assert "diverged at t = 0.00 s" in err and "non-finite or beyond" in err
