"""Plants with more inputs than outputs: the steady state is a family, and the anchor "min-norm"
takes its member of least (weighted) mean square of every state and input on each orbit, posed as
what it is: the min_norm formulation (the general rows and their stationarity rows, square), or
by Ipopt as least mean square subject to the general rows (discretise, then optimise).

Referees, none of them regsym code:

* models/dual_drive.py (a pendulum with a motor and a thruster, weighted 1 and 4): the states are
  fixed by the output and the least-norm split of the joint torque is pointwise, in closed form;
* a linear plant whose free input also moves a state (the free direction enters the dynamics):
  the steady state is x = Pi w, u = Gamma w and the least mean square on a circle is the least
  weighted Frobenius norm of (Pi, Gamma) subject to the Sylvester rows, a least-squares problem
  solved here by NumPy on the Kronecker form;
* a nonlinear variant of it: the min_norm rows by Newton, Ipopt's NLP and the Taylor series of
  the min_norm rows agree.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_torus import _derived

from regsym.errors import InputError, ModelError
from regsym.paths import MODELS_DIR
from regsym.solution.baseline.disc import solve_disc
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.protocol import steady_state
from regsym.solution.steady import orbit_w, trim
from regsym.symbolic.model import load_model

DUAL = (MODELS_DIR / "dual_drive.py").read_text()
G, L, M, B, RT = 9.81, 0.5, 1.2, 0.3, 0.4


def dual_closed_form(w, om, wm=1.0, wt=4.0):
    """The least-norm steady state of dual_drive by name at points w [N, 2] (the model's docstring)."""
    g = M * L**2 * (-(om**2) * w[:, 0] + (G / L) * np.sin(w[:, 0])) + B * om * w[:, 1]
    d = 1 / wm + RT**2 / wt
    return {"theta": w[:, 0], "omega": om * w[:, 1], "u_m": g / (wm * d), "u_t": RT * g / (wt * d)}


def worst(sol, w, om, ref: dict) -> float:
    """max over names and points of |v - ref| / max(1, |ref|)."""
    ss = steady_state(sol, w, np.full((len(w), 1), om))
    return max(float(np.max(np.abs(ss[k] - v) / np.maximum(1.0, np.abs(v)))) for k, v in ref.items())


@pytest.fixture(scope="module")
def dual():
    from regsym.symbolic.generated import load_generated

    return load_generated("dual_drive")


def _circle(r, n=41, shift=0.137):
    return orbit_w(r, 2 * np.pi * np.arange(n) / n + shift)


def test_dual_drive_every_solver_gives_the_closed_form_least_norm_member(dual):
    om, r = 1.1, 1.2
    w = _circle(r)
    ref = dual_closed_form(w, om)
    newton = solve_orbit(dual, radius=r, mu={"Omega": om}, anchor="min-norm")
    ipopt = solve_orbit(dual, radius=r, mu={"Omega": om}, anchor="min-norm", solver="ipopt")
    assert newton.formulation == "min_norm" and ipopt.formulation == "reduced"  # two methods
    assert worst(newton, w, om, ref) < 1e-10 and worst(ipopt, w, om, ref) < 1e-10
    # Ipopt's least norm subject to the general rows (every state in the norm): the same member
    general = solve_orbit(dual, radius=r, mu={"Omega": om}, solver="ipopt", formulation="general", anchor="min-norm")
    assert general.formulation == "general" and worst(general, w, om, ref) < 1e-10
    rng = np.random.default_rng(0)
    r_, a_ = 0.95 * np.sqrt(rng.uniform(size=200)), rng.uniform(0, 2 * np.pi, 200)
    wd = np.column_stack([r_ * np.cos(a_), r_ * np.sin(a_)])  # inside the disc of radius 1
    series = solve_taylor(dual, order=15, radius=1.2, mu={"Omega": om}, anchor="min-norm", warn=False)
    assert series.formulation == "min_norm" and worst(series, wd, om, dual_closed_form(wd, om)) < 1e-10
    disc = solve_disc(dual, radius=1.0, mu={"Omega": om}, anchor="min-norm")
    assert disc.valid(wd, np.full((len(wd), 1), om)).all()
    assert worst(disc, wd, om, dual_closed_form(wd, om)) < 1e-10
    t = trim(dual, {"Omega": om}, anchor="min-norm")  # w = 0: every value zero, the multiplier too
    assert max(abs(t[k]) for k in ("theta", "omega", "u_m", "u_t", "nu_F1")) < 1e-12


def test_the_least_norm_equations_on_the_reduced_rows_are_the_general_ones_member(tmp_path, dual):
    """dual_drive's reduction eliminates theta and omega, functions of w alone: its min_norm rows
    are the one force row and the pointwise split (one multiplier, no L_s); without the reduction
    they are the general rows' (a multiplier per row, L_s nu terms). Both give the closed form."""
    mn = dual.meta["formulations"]["min_norm"]
    assert mn["sigma"] == ["c_m", "c_t", "nu_F1"] and mn["jet_order"] == 0
    _, plain = _derived(tmp_path, "dual_general", DUAL[: DUAL.index("reduction = Reduction(")])
    assert plain.meta["formulations"]["min_norm"]["sigma"][:4] == ["pi_theta", "pi_omega", "c_m", "c_t"]
    om, r = 0.9, 1.1
    w = _circle(r)
    ref = dual_closed_form(w, om)
    for g in (dual, plain):
        assert worst(solve_orbit(g, radius=r, mu={"Omega": om}, anchor="min-norm"), w, om, ref) < 1e-10


def test_the_weights_pick_the_member(tmp_path, dual):
    _, plain = _derived(tmp_path, "dual_plain", DUAL.replace("input_weights = {u_m: 1.0, u_t: 4.0}\n", ""))
    assert "input_weights" not in plain.meta and dual.meta["input_weights"] == {"u_m": 1.0, "u_t": 4.0}
    om, r = 0.7, 1.0
    w = _circle(r)
    sol = solve_orbit(plain, radius=r, mu={"Omega": om}, anchor="min-norm")
    assert worst(sol, w, om, dual_closed_form(w, om, 1.0, 1.0)) < 1e-10
    weighted = dual_closed_form(w, om)
    assert np.max(np.abs(steady_state(sol, w, np.full((len(w), 1), om))["u_t"] - weighted["u_t"])) > 0.1


LINEAR = '''
"""Linear, two inputs for one output; the second input drives x2, which moves x1."""
import sympy as sp
x1, x2 = sp.symbols("x1 x2", real=True)
u1, u2 = sp.symbols("u1 u2", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
states = [x1, x2]
inputs = [u1, u2]
exo_states = [w1, w2]
exo_params = {Omega: (0.5, 1.5)}
params = {}
input_weights = {u1: 2.0}
f = [x2 + u1, -x2 + 0.5 * x1 + u2 + NONLINEAR]
h = [x1 - w1]
s = [Omega * w2, -Omega * w1]
'''


def _linear_least_norm(om, wts=(1.0, 1.0, 2.0, 1.0)):
    """(Pi, Gamma) [2, 2] of least weighted Frobenius norm (weights of x1, x2, u1, u2) subject to
    Pi S = A Pi + B Gamma, C Pi = E (x = Pi w, u = Gamma w): NumPy's least-norm least squares."""
    S = np.array([[0.0, om], [-om, 0.0]])  # w' = S w
    A = np.array([[0.0, 1.0], [0.5, -1.0]])
    Bm = np.eye(2)
    C, E = np.array([[1.0, 0.0]]), np.array([[1.0, 0.0]])
    I2 = np.eye(2)
    # unknowns vec(Pi), vec(Gamma) (column-major); vec(P S) = (S^T kron I) vec(P)
    rows = np.vstack(
        [
            np.hstack([np.kron(S.T, I2) - np.kron(I2, A), -np.kron(I2, Bm)]),
            np.hstack([np.kron(I2, C), np.zeros((2, 4))]),
        ]
    )
    rhs = np.concatenate([np.zeros(4), E.ravel(order="F")])
    scale = np.sqrt(np.tile(np.asarray(wts[:2]), 2).tolist() + np.tile(np.asarray(wts[2:]), 2).tolist())
    z = np.linalg.lstsq(rows / scale, rhs, rcond=None)[0] / scale
    return z[:4].reshape(2, 2, order="F"), z[4:].reshape(2, 2, order="F")


def test_a_free_input_that_moves_a_state_is_the_least_weighted_frobenius_norm(tmp_path):
    _, lin = _derived(tmp_path, "two_input_linear", LINEAR.replace("NONLINEAR", "0"))
    om, r = 0.9, 1.3
    Pi, Gam = _linear_least_norm(om)
    w = _circle(r)
    x, u = w @ Pi.T, w @ Gam.T
    ref = {"x1": x[:, 0], "x2": x[:, 1], "u1": u[:, 0], "u2": u[:, 1]}
    assert np.ptp(ref["x2"]) > 0.1 and np.ptp(ref["u1"]) > 0.1  # the free direction is spread over both
    for solver in ("newton", "ipopt"):
        assert worst(solve_orbit(lin, radius=r, mu={"Omega": om}, anchor="min-norm", solver=solver), w, om, ref) < 1e-10
    series = solve_taylor(lin, order=3, radius=r, mu={"Omega": om}, anchor="min-norm", warn=False)
    assert worst(series, w, om, ref) < 1e-10
    # the pointwise split (u1 + x2 and u2 chosen at each w alone) is another member, and not this one
    assert np.max(np.abs(Gam)) > 1e-3 and abs(Pi[1, 0]) + abs(Pi[1, 1]) > 1e-3


def test_least_norm_equations_on_a_reduction_whose_rows_hold_l_s(tmp_path):
    """The linear plant with a reduction that pins x1 = w1 (a function of w alone): its min_norm
    rows are built on the two reduced rows, which hold L_s of x2, so the stationarity rows take
    L_s of the multipliers; the same least weighted Frobenius norm, by Newton and Ipopt."""
    text = LINEAR.replace("NONLINEAR", "0").replace(
        "import sympy as sp\n", "import sympy as sp\nfrom regsym.model import Reduction, Solve\n"
    )
    _, red = _derived(
        tmp_path,
        "two_input_reduced",
        text + "reduction = Reduction(unknowns=[x2, u1, u2], steps=[Solve(['h1'], [x1])])\n",
    )
    mn = red.meta["formulations"]["min_norm"]
    assert mn["sigma"] == ["pi_x2", "c_u1", "c_u2", "nu_F1", "nu_F2"] and mn["jet_order"] == 1
    om, r = 0.9, 1.3
    Pi, Gam = _linear_least_norm(om)
    w = _circle(r)
    x, u = w @ Pi.T, w @ Gam.T
    ref = {"x1": x[:, 0], "x2": x[:, 1], "u1": u[:, 0], "u2": u[:, 1]}
    for solver in ("newton", "ipopt"):
        assert worst(solve_orbit(red, radius=r, mu={"Omega": om}, anchor="min-norm", solver=solver), w, om, ref) < 1e-10
    series = solve_taylor(red, order=3, radius=r, mu={"Omega": om}, anchor="min-norm", warn=False)
    assert worst(series, w, om, ref) < 1e-10
    # a reduction that eliminates u1 = L_s x1 - x2 (a function of the unknown x2): its rows' norm
    # would leave u1 out, so the least-norm equations (and Ipopt's NLP) stay on the general rows
    steps = "[Solve(['h1'], [x1]), Solve(['dot_x1'], [u1])]"
    _, dep = _derived(
        tmp_path, "two_input_dependent", text + f"reduction = Reduction(unknowns=[x2, u2], steps={steps})\n"
    )
    assert dep.meta["formulations"]["min_norm"]["base"] == "general"
    for solver in ("newton", "ipopt"):
        sol = solve_orbit(dep, radius=r, mu={"Omega": om}, anchor="min-norm", solver=solver)
        assert worst(sol, w, om, ref) < 1e-10, solver


def test_a_nonlinear_free_direction_newton_ipopt_and_the_series_agree(tmp_path):
    _, nl = _derived(tmp_path, "two_input_nonlinear", LINEAR.replace("NONLINEAR", "0.3 * sp.sin(x1) * x2"))
    om, r = 1.2, 0.8
    w = _circle(r)
    newton = solve_orbit(nl, radius=r, mu={"Omega": om}, anchor="min-norm")
    ipopt = solve_orbit(nl, radius=r, mu={"Omega": om}, anchor="min-norm", solver="ipopt")
    ref = steady_state(ipopt, w, np.full((len(w), 1), om))
    names = ("x1", "x2", "u1", "u2")
    assert worst(newton, w, om, {k: ref[k] for k in names}) < 1e-10
    series = solve_taylor(nl, order=20, radius=1.0, mu={"Omega": om}, anchor="min-norm", warn=False)
    assert worst(series, w, om, {k: ref[k] for k in names}) < 1e-9
    lin = _derived(tmp_path, "two_input_lin2", LINEAR.replace("NONLINEAR", "0"))[1]
    far = solve_orbit(lin, radius=r, mu={"Omega": om}, anchor="min-norm")
    assert worst(far, w, om, {k: ref[k] for k in names}) > 1e-3  # the nonlinearity matters


def test_the_default_refuses_naming_the_anchor_and_what_it_means(dual):
    with pytest.raises(InputError) as exc:
        solve_orbit(dual, radius=1.0, mu={"Omega": 1.0})
    text = str(exc.value)
    assert "1 rows for 2 unknowns" in text and "2 inputs for 1 output" in text and '"min-norm"' in text
    assert exc.value.remedy == {"anchor": "min-norm"}
    for solve in (
        lambda: solve_taylor(dual, order=3, mu={"Omega": 1.0}),
        lambda: solve_disc(dual, radius=1.0, mu={"Omega": 1.0}),
    ):
        with pytest.raises(InputError, match="free input direction"):
            solve()


def test_models_that_cannot_have_a_least_norm_member_are_refused_at_load(tmp_path):
    two_out = DUAL.replace("h = [theta - w1]", "h = [theta - w1, omega - Omega * w2, theta + omega]").replace(
        "input_weights = {u_m: 1.0, u_t: 4.0}\n", ""
    )
    cases = {
        "more_outputs": (two_out, "h", "more outputs than inputs"),
        "square_weighted": (
            DUAL.replace("h = [theta - w1]", "h = [theta - w1, omega - Omega * w2]"),
            "input_weights",
            "inputs are not free",
        ),
        "weight_name": (
            DUAL.replace("{u_m: 1.0, u_t: 4.0}", "{u_m: 1.0, theta: 4.0}"),
            "input_weights[theta]",
            "not an input",
        ),
        "weight_value": (
            DUAL.replace("{u_m: 1.0, u_t: 4.0}", "{u_m: 1.0, u_t: -4.0}"),
            "input_weights[u_t]",
            "positive",
        ),
    }
    for name, (text, item, words) in cases.items():
        path = tmp_path / f"{name}.py"
        path.write_text(text)
        with pytest.raises(ModelError) as exc:
            load_model(path)
        assert exc.value.item == item and words in exc.value.problem and str(path) in str(exc.value)


def test_cli_refuses_then_solves_with_the_anchor(tmp_path):
    env = dict(os.environ)
    base = [
        sys.executable,
        "-m",
        "regsym",
        "baseline",
        "dual_drive",
        "--method",
        "orbit",
        "--radius",
        "1",
        "--set",
        "Omega=1",
    ]
    out = tmp_path / "orbit"
    p = subprocess.run([*base, "--out", str(out)], capture_output=True, text=True, env=env)
    assert p.returncode == 2 and "--anchor min-norm" in p.stderr and not out.exists()
    p = subprocess.run([*base, "--anchor", "min-norm", "--out", str(out)], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    meta = json.loads((out / "solution.json").read_text())
    assert meta["formulation"] == "min_norm" and meta["config"]["anchor"] == "min-norm"
    # the closed loop on the least-norm manifold: the regulator applies the two inputs it gives
    sim = [sys.executable, "-m", "regsym", "simulate", str(out), "--set", "w1=1", "--set", "Omega=1", "--T", "20"]
    p = subprocess.run([*sim, "--json", "--out", str(tmp_path / "sim")], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["mean_abs_error"]["e1"] < 1e-8  # 1.1e-9 (the pendulum's orbit Solution: the same)


def test_the_pinn_learns_the_least_norm_member_and_states_its_error(dual):
    """A short random-features training (17 s here): the network learns the weighted least-norm
    member, not another one (the unweighted member's u_t is about 1.7 away at |w| = 1.5), and
    its error map bounds its error wherever it calls a point valid."""
    from seeded import seeded_train, short_features_config

    cfg = short_features_config(**{"validation.anchor": "min-norm"})
    sol = seeded_train(dual, cfg)
    assert sol.formulation == "min_norm" and sol.anchor == "refuse"  # the min_norm rows are regular
    rng = np.random.default_rng(3)
    n = 1000
    r, a = 1.5 * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, n)
    w = np.column_stack([r * np.cos(a), r * np.sin(a)])
    om = rng.uniform(0.25, 1.5, n)
    ss = steady_state(sol, w, om[:, None])
    ref = dual_closed_form(w, om)  # om [n]: the formulas broadcast
    true = np.max([np.abs(ss[k] - v) / np.maximum(1.0, np.abs(v)) for k, v in ref.items()], axis=0)
    assert np.median(true) < 5e-3 and true.max() < 5e-2
    valid = sol.valid(w, om[:, None])
    assert valid.mean() > 0.1 and np.all(true[valid] <= sol.tol)  # 21 % here
    est = sol.error_estimate(w, om[:, None])
    assert np.all(est[valid] >= true[valid])


ARCSINE = '''
"""x1' = u1, q' = x1 / cos(q) (so sin(q)' = x1), e = x1 - w1: pi_q = asin(C(|w|^2) - w2 / Omega)."""
import sympy as sp
x1, q, u1 = sp.symbols("x1 q u1", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
states = [x1, q]
inputs = [u1]
exo_states = [w1, w2]
exo_params = {Omega: (1.0, 2.0)}
params = {}
f = [u1, x1 / sp.cos(q)]
h = [x1 - w1]
s = [Omega * w2, -Omega * w1]
'''


def test_a_square_family_whose_free_constant_enters_nonlinearly(tmp_path):
    """sin(pi_q) = C - w2 / Omega for any C constant on each orbit: the family's null direction
    1 / cos(q) turns with C, so projecting out one null space and re-solving does not settle. Its
    least mean square member is C = 0 (the mean of asin(C - a sin t)^2 is even in C), pi_q = -asin(w2 /
    Omega): Newton on the rows and N(x)^T x = 0 (the null space taken afresh at every iterate) and
    Ipopt's least-norm NLP both find it, at |w2| / Omega up to 0.87."""
    _, g = _derived(tmp_path, "arcsine_cyclic", ARCSINE)
    om, r = 1.5, 1.3
    w = _circle(r)
    ref = {"x1": w[:, 0], "q": -np.arcsin(w[:, 1] / om), "u1": om * w[:, 1]}
    for solver in ("newton", "ipopt"):
        sol = solve_orbit(g, radius=r, mu={"Omega": om}, anchor="min-norm", solver=solver)
        assert sol.metrics["null_dim"] == 1 and sol.metrics["null_unknowns"] == ["pi_q"]
        assert worst(sol, w, om, ref) < 1e-10, solver
    from regsym.errors import NumericalError
    from regsym.solution.solvability import NotUnique

    with pytest.raises(NumericalError, match="no steady state found"):  # |w2| / Omega reaches 1.07: none
        solve_orbit(g, radius=1.6, mu={"Omega": om}, anchor="min-norm", solver="ipopt")
    with pytest.raises(NotUnique) as exc:  # the default: a refusal naming the remedy
        solve_orbit(g, radius=r, mu={"Omega": om})
    assert exc.value.remedy == {"anchor": "min-norm"} and "pi_q" in str(exc.value)


def test_a_singular_trim_whose_orbits_are_regular(tmp_path):
    """x2' = w1^2 (x2 + 1) / 100: any x2 is a trim (w = 0), but on an orbit x2 = -1 is the only
    steady state. The anchor that the trim's refusal names must solve the orbit as it is."""
    text = LINEAR.replace("NONLINEAR", "0").replace(
        "f = [x2 + u1, -x2 + 0.5 * x1 + u2 + 0]", "f = [u1, w1**2 * (x2 + 1) / 100]"
    )
    text = text.replace("inputs = [u1, u2]", "inputs = [u1]").replace("input_weights = {u1: 2.0}\n", "")
    text = text.replace('u1, u2 = sp.symbols("u1 u2", real=True)', 'u1 = sp.Symbol("u1", real=True)')
    _, g = _derived(tmp_path, "singular_trim", text)
    om, r = 1.0, 0.5
    w = _circle(r)
    sol = solve_orbit(g, radius=r, mu={"Omega": om}, anchor="min-norm")
    assert worst(sol, w, om, {"x1": w[:, 0], "x2": -np.ones(len(w)), "u1": om * w[:, 1]}) < 1e-10
