"""Several tones and biases: the model's exosystem of tones and constant biases, and the torus
collocation baseline against steady states computed here independently (a Sylvester equation for a
zero dynamics driven by the square of a two-tone signal, a closed form through a sine)."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy.linalg import solve_sylvester

from regsym.errors import InputError, ModelError, NumericalError, OptionError
from regsym.solution.baseline.torus import interpolate, lie_matrix, solve_torus, torus_w
from regsym.solution.protocol import steady_state
from regsym.symbolic.codegen import write_generated
from regsym.symbolic.derive import derive
from regsym.symbolic.generated import load_generated
from regsym.symbolic.model import load_model

HEAD = """
import sympy as sp
x1, z = sp.symbols("x1 z", real=True)
u1 = sp.Symbol("u1", real=True)
w1, w2, w3, w4, b = sp.symbols("w1 w2 w3 w4 b", real=True)
Om1, Om2 = sp.symbols("Om1 Om2", positive=True)
a = sp.Symbol("a", positive=True)
"""

# zero dynamics z' = -a z + x^2 driven by x = w1 + w3 + b: pi_z is the quadratic form of a
# Sylvester equation (below), quasi-periodic where Om1 / Om2 is irrational
SQUARE = (
    HEAD
    + """
states = [x1, z]
inputs = [u1]
exo_states = [w1, w2, w3, w4, b]
exo_params = {Om1: (0.5, 0.8), Om2: (1.0, 1.4)}
exo_radius = [1.0, 0.6]
exo_bias = {b: (-0.5, 0.5)}
params = {a: 0.7}
f = [u1, -a * z + x1**2]
h = [x1 - (w1 + w3 + b)]
s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3, 0]
"""
)

# a pendulum-like plant tracking the product of two tones: pi_x = w1 w3, u = L_s^2 pi_x + sin(pi_x)
PRODUCT = (
    HEAD
    + """
v = sp.Symbol("v", real=True)
states = [x1, v]
inputs = [u1]
exo_states = [w1, w2, w3, w4]
exo_params = {Om1: (0.5, 0.8), Om2: (1.0, 1.4)}
exo_radius = [0.9, 0.6]
params = {a: 0.4}
f = [v, -sp.sin(x1) - a * v + u1]
h = [x1 - w1 * w3]
s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3]
"""
)


# x1'' = -x1 + z, z' = u1: a transmission zero at 1 rad/s, tracking the product w1 w3 (harmonics Om1 +- Om2)
RESONANT = (
    HEAD
    + """
v = sp.Symbol("v", real=True)
states = [x1, v, z]
inputs = [u1]
exo_states = [w1, w2, w3, w4]
exo_params = {Om1: (0.2, 0.8), Om2: (0.2, 0.8)}
exo_radius = [0.5, 0.5]
params = {a: 1.0}
f = [v, -a * x1 + z, u1]
h = [z - w1 * w3]
s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3]
"""
)


def _derived(tmp_path, name, text):
    path = tmp_path / f"{name}.py"
    path.write_text(textwrap.dedent(text))
    write_generated(derive(load_model(path)), root=tmp_path / "gen")
    return path, load_generated(path, root=tmp_path / "gen")


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    return _derived(tmp_path_factory.mktemp("square"), "two_tone_square", SQUARE)


def _exo_matrix(om1, om2):
    S = np.zeros((5, 5))
    S[0, 1], S[1, 0], S[2, 3], S[3, 2] = om1, -om1, om2, -om2
    return S


def sylvester_pi_z(w, om1, om2, a=0.7):
    """pi_z(w) = w^T P w with L_s(w^T P w) = w^T (S^T P + P S) w = -a w^T P w + w^T Q w, Q = c c^T
    for x = c.w: (S^T + a/2) P + P (S + a/2) = Q, scipy's Bartels-Stewart (not regsym)."""
    S = _exo_matrix(om1, om2)
    c = np.array([1.0, 0.0, 1.0, 0.0, 1.0])
    A = S.T + 0.5 * a * np.eye(5)
    P = solve_sylvester(A, A.T, np.outer(c, c))
    return np.einsum("ni,ij,nj->n", w, P, w)


def test_model_records_tones_and_biases(square):
    _, g = square
    assert g.meta["exo_tones"] == [[0, 1], [2, 3]] and g.meta["exo_biases"] == [4]
    assert g.meta["exo_radius"] == [1.0, 0.6] and g.meta["exo_bias_ranges"] == {"b": [-0.5, 0.5]}
    assert g.numpy is not None


@pytest.mark.parametrize(
    "change, item",
    [
        (
            ("s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3, 0]", "s = [Om1 * w2, -Om1 * w1, Om2 * w4, Om2 * w3, 0]"),
            "s",
        ),
        (
            ("s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3, 0]", "s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3, b]"),
            "s[4]",
        ),
        (
            (
                "s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3, 0]",
                "s = [Om1 * w2, -Om1 * w1 * w1, Om2 * w4, -Om2 * w3, 0]",
            ),
            "s",
        ),
        (("exo_radius = [1.0, 0.6]", "exo_radius = 1.0"), "exo_radius"),
        (("exo_radius = [1.0, 0.6]", "exo_radius = [1.0, 0.6, 2.0]"), "exo_radius"),
        (("exo_bias = {b: (-0.5, 0.5)}", "exo_bias = {}"), "exo_bias"),
        (("exo_bias = {b: (-0.5, 0.5)}", "exo_bias = {w1: (0, 1), b: (0, 1)}"), "exo_bias"),
    ],
)
def test_exosystems_not_of_tones_and_biases_are_refused_by_item(tmp_path, change, item):
    path = tmp_path / "bad.py"
    path.write_text(textwrap.dedent(SQUARE.replace(*change)))
    with pytest.raises(ModelError) as exc:
        load_model(path)
    assert exc.value.item == item and str(path) in str(exc.value)


def test_torus_collocation_matches_the_sylvester_steady_state(square):
    """Incommensurate frequencies (Om1 / Om2 = 0.6 / (0.6 sqrt 3)), a bias: every state and the input
    at random points of the torus against the Sylvester solution (and the closed forms of x and u)."""
    _, g = square
    om1, om2 = 0.6, 0.6 * np.sqrt(3)
    sol = solve_torus(g, radii=[1.0, 0.6], mu={"Om1": om1, "Om2": om2}, bias={"b": 0.3})
    assert sol.metrics["relative_change"] < 1e-10
    rng = np.random.default_rng(3)
    th = 2 * np.pi * rng.random((300, 2))
    w = torus_w([[0, 1], [2, 3]], [4], 5, [1.0, 0.6], [0.3], th)
    mu = np.tile([om1, om2], (len(w), 1))
    ss = steady_state(sol, w, mu)
    assert np.all(ss["valid"])
    x = w[:, 0] + w[:, 2] + w[:, 4]
    assert np.abs(ss["x1"] - x).max() < 1e-10
    assert np.abs(ss["u1"] - (om1 * w[:, 1] + om2 * w[:, 3])).max() < 1e-10
    assert np.abs(ss["z"] - sylvester_pi_z(w, om1, om2)).max() < 1e-10
    # off the torus (another radius, another bias) the Solution is not valid
    w_off = w.copy()
    w_off[:, 4] = 0.2
    assert not np.any(sol.valid(w_off, mu))


def test_torus_collocation_matches_the_closed_form_through_a_sine(tmp_path):
    """pi_x = w1 w3 (harmonics Om1 +- Om2), u = L_s^2(w1 w3) + a L_s(w1 w3) + sin(w1 w3): not a
    polynomial; commensurate frequencies (Om2 = 2 Om1) work alike."""
    _, g = _derived(tmp_path, "two_tone_product", PRODUCT)
    for om1, om2 in [(0.55, 1.1), (0.7, 1.3)]:
        sol = solve_torus(g, radii=[0.9, 0.6], mu={"Om1": om1, "Om2": om2})
        th = 2 * np.pi * np.random.default_rng(5).random((200, 2))
        w = torus_w([[0, 1], [2, 3]], [], 4, [0.9, 0.6], [], th)
        ss = steady_state(sol, w, np.tile([om1, om2], (len(w), 1)))
        w1, w2, w3, w4 = w.T
        p = w1 * w3
        lp = om1 * w2 * w3 + om2 * w1 * w4
        l2p = -(om1**2 + om2**2) * w1 * w3 + 2 * om1 * om2 * w2 * w4
        assert np.abs(ss["x1"] - p).max() < 1e-10
        assert np.abs(ss["v"] - lp).max() < 1e-10
        assert np.abs(ss["u1"] - (l2p + 0.4 * lp + np.sin(p))).max() < 1e-10


def test_interpolation_and_lie_matrix_are_exact_on_trigonometric_polynomials():
    """The grid's L_s and the interpolant's jet against d/dt of cos(2 th1 - th2) + sin(th1 + 3 th2)."""
    om = [0.7, 1.9]
    M = 9
    th = np.array([(2 * np.pi * i / M, 2 * np.pi * j / M) for i in range(M) for j in range(M)])

    def f(t):
        return np.cos(2 * t[:, 0] - t[:, 1]) + np.sin(t[:, 0] + 3 * t[:, 1])

    def df(t):
        return -(2 * om[0] - om[1]) * np.sin(2 * t[:, 0] - t[:, 1]) + (om[0] + 3 * om[1]) * np.cos(
            t[:, 0] + 3 * t[:, 1]
        )

    assert np.abs(lie_matrix(M, om) @ f(th) - df(th)).max() < 1e-12
    pts = 2 * np.pi * np.random.default_rng(1).random((50, 2))
    s, d1, d2 = interpolate(f(th).reshape(1, M, M), om, pts)
    assert np.abs(s[:, 0] - f(pts)).max() < 1e-12 and np.abs(d1[:, 0] - df(pts)).max() < 1e-12
    h = 1e-4
    flow = np.array(om) * h
    assert np.abs(d2[:, 0] - (f(pts + flow) - 2 * f(pts) + f(pts - flow)) / h**2).max() < 1e-5


def test_torus_inputs_that_do_not_fit_are_refused(square):
    _, g = square
    for radii in ([1.0], [1.0, -0.5]):
        with pytest.raises(OptionError, match="one finite radius >= 0 per tone"):
            solve_torus(g, radii=radii, mu={"Om1": 0.6, "Om2": 1.1})
    with pytest.raises(OptionError, match="not a bias state"):
        solve_torus(g, radii=[1.0, 0.5], mu={"Om1": 0.6, "Om2": 1.1}, bias={"w1": 0.1})


MU = {"Om1": 0.6, "Om2": 1.1}


def test_the_one_tone_solvers_refuse_several_tones_by_name(square):
    from regsym.solution.baseline.disc import solve_disc
    from regsym.solution.baseline.orbit import solve_orbit

    _, g = square
    for solve in (lambda: solve_orbit(g, radius=0.5, mu=MU), lambda: solve_disc(g, radius=0.5, mu=MU)):
        with pytest.raises(InputError, match="one tone") as exc:
            solve()
        assert "torus" in str(exc.value)


def test_resonant_frequencies_are_refused_naming_the_harmonic(tmp_path):
    """A plant whose linearisation has a transmission zero at 1 rad/s (x1'' = -x1 + z, z' = u1: an
    undamped oscillator behind an integrator) meets it at Om1 + Om2 = 1: refused by harmonic."""
    text = RESONANT
    _, g = _derived(tmp_path, "resonant", text)
    with pytest.raises(NumericalError, match="resonant") as exc:
        solve_torus(g, radii=[0.5, 0.5], mu={"Om1": 0.4, "Om2": 0.6})
    k1, k2 = (int(v) for v in str(exc.value).split("harmonic [")[1].split("]")[0].split(","))
    assert abs(abs(0.4 * k1 + 0.6 * k2) - 1.0) < 1e-12  # k.Om on the zero's frequency, 1 rad/s


def test_baseline_and_eval_commands_on_a_torus(square, tmp_path):
    """`regsym baseline MODEL --method torus --radius R1,R2 --set ...` saves a Solution that loads
    and that `regsym eval` evaluates at points with a column per exosystem state and parameter."""
    path, _ = square
    gen_root = path.parent / "gen"
    out = tmp_path / "torus"
    env = {**os.environ, "REGSYM_GENERATED": str(gen_root)}
    cmd = [sys.executable, "-m", "regsym", "baseline", str(path), "--method", "torus", "--radius", "1.0,0.6"]
    cmd += ["--set", "Om1=0.6", "--set", "Om2=1.1", "--set", "b=0.3", "--out", str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["kind"] == "torus"
    pts = tmp_path / "pts.csv"
    pts.write_text("w1,w2,w3,w4,b,Om1,Om2\n1,0,0.6,0,0.3,0.6,1.1\n0,1,0,0.6,0.3,0.6,1.1\n0.5,0,0.6,0,0.3,0.6,1.1\n")
    run = subprocess.run(
        [sys.executable, "-m", "regsym", "eval", str(out), "--points", str(pts), "--json"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    points = json.loads(run.stdout)["points"]
    assert [p["valid"] for p in points] == [True, True, False]
    assert abs(points[0]["x1"] - 1.9) < 1e-10 and abs(points[1]["u1"] - (0.6 * 1 + 1.1 * 0.6)) < 1e-10
    assert "torus" in points[2]["reason"]


@pytest.mark.parametrize("om1, om2", [(0.6, 1.1), (0.55, 1.1)])  # incommensurate and Om2 = 2 Om1
def test_helicopter_on_a_two_wave_deck_solves_the_model_file_equations(gen, om1, om2):
    """The shipped helicopter_sea model on the torus (2 m swell, 1 m wave): independently of regsym's
    derivation and code, along the exosystem's exact flow d/dt pi(w(t)) = f(pi, c, w) (4th-order
    central differences in t, the model file's f lambdified by sympy) and h(pi, w) = 0, every state
    and input; and as the second wave vanishes, the torus tends to orbit collocation of the
    one-tone helicopter (another model file, another solver)."""
    import sympy as sp
    from references import model_module

    from regsym.solution.baseline.orbit import solve_orbit

    mod = model_module("helicopter_sea")
    args = [mod.states, mod.inputs, mod.exo_states]
    f = sp.lambdify(args, [sp.sympify(e).xreplace(mod.params) for e in mod.f])
    h = sp.lambdify([mod.states, mod.exo_states], [sp.sympify(e).xreplace(mod.params) for e in mod.h])
    g = gen("helicopter_sea")
    R = np.array([2.0, 1.0])
    sol = solve_torus(g, radii=R, mu={"Om1": om1, "Om2": om2})
    th0 = 2 * np.pi * np.random.default_rng(2).random((40, 2))
    dt = 1e-3

    def at(t):
        th = th0 + t * np.array([om1, om2])  # the flow: each tone's phase at its frequency
        w = torus_w([[0, 1], [2, 3]], [], 4, R, [], th)
        ss = steady_state(sol, w, np.tile([om1, om2], (len(w), 1)))
        return w, np.array([ss[n] for n in g.meta["states"]]), np.array([ss[n] for n in g.meta["inputs"]])

    w, x, u = at(0.0)
    xs = [at(k * dt)[1] for k in (-2, -1, 1, 2)]
    dxdt = (xs[0] - 8 * xs[1] + 8 * xs[2] - xs[3]) / (12 * dt)
    rhs = np.array(f(list(x), list(u), list(w.T)), dtype=float)
    assert np.max(np.abs(dxdt - rhs)) < 1e-8
    assert np.max(np.abs(np.array(h(list(x), list(w.T)), dtype=float))) < 1e-12
    # the second wave of 1e-5 m: the one-tone steady state on |w| = 2, but for a response linear in
    # that wave (pz follows it with gain 1)
    small = solve_torus(g, radii=[2.0, 1e-5], mu={"Om1": om1, "Om2": om2})
    orbit = solve_orbit(gen("helicopter"), radius=2.0, mu={"Omega": om1})
    th = 2 * np.pi * np.random.default_rng(4).random((30, 2))
    ss_t = steady_state(small, torus_w([[0, 1], [2, 3]], [], 4, [2.0, 1e-5], [], th), np.tile([om1, om2], (30, 1)))
    w1 = np.column_stack([2.0 * np.cos(th[:, 0]), -2.0 * np.sin(th[:, 0])])
    ss_o = steady_state(orbit, w1, np.full((30, 1), om1))
    for n in g.meta["states"] + g.meta["inputs"]:  # the response to the 1e-5 wave is linear in it
        assert np.max(np.abs(ss_t[n] - ss_o[n])) < 10 * 1e-5 * max(1.0, np.abs(ss_o[n]).max()), n


def test_closed_loop_on_the_two_wave_deck_stays_on_the_manifold(gen, tmp_path):
    """`regsym simulate` of the helicopter's torus Solution from a point of its torus: the plant
    started on pi(w(0)) under u = c(w) + K (x - pi(w)), the deck moving with both waves for 5 s:
    the regulation error stays at round-off (a wrong steady state would make it grow at once)."""
    import regsym.cli.main as cli

    sol = solve_torus(gen("helicopter_sea"), radii=[2.0, 1.0], mu={"Om1": 0.6, "Om2": 1.1})
    folder = sol.save(tmp_path / "torus")
    out = tmp_path / "sim"
    sets = ["--set", "w1=0", "--set", "w2=2", "--set", "w3=1", "--set", "Om1=0.6", "--set", "Om2=1.1"]
    assert cli.main(["simulate", str(folder), *sets, "--T", "5", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert max(summary["mean_abs_error"].values()) < 1e-9, summary["mean_abs_error"]
    # started off the torus (another radius of the second wave) the point is not valid: refused
    off = [*sets[:4], "--set", "w3=0.5", *sets[6:]]
    assert cli.main(["simulate", str(folder), *off, "--T", "5", "--out", str(tmp_path / "off")]) == 2
    assert not (tmp_path / "off").exists()


def test_torus_by_ipopt_is_newtons(square):
    """--solver ipopt poses the same rows as an NLP: the same steady state as Newton's, to 1e-9."""
    _, g = square
    mu = {"Om1": 0.6, "Om2": 1.1}
    a = solve_torus(g, radii=[1.0, 0.6], mu=mu, bias={"b": -0.2})
    b = solve_torus(g, radii=[1.0, 0.6], mu=mu, bias={"b": -0.2}, solver="ipopt")
    assert b.config["solver"] == "ipopt" and a.arrays["nodes"].shape == b.arrays["nodes"].shape
    assert np.abs(a.arrays["nodes"] - b.arrays["nodes"]).max() < 1e-9


def test_a_non_minimum_phase_plant_tracking_two_tones_matches_its_sylvester_solution(tmp_path):
    """The zero dynamics unstable (z' = +a z + x1^2, a > 0: non-minimum phase): the steady state is
    the one bounded solution, pi_z = w^T P w with (S^T - a/2) P + P (S - a/2) = Q (scipy), a second
    method independent of regsym; torus collocation within 1e-10 of it, every state and the input."""
    _, g = _derived(tmp_path, "two_tone_nmp", SQUARE.replace("f = [u1, -a * z + x1**2]", "f = [u1, a * z + x1**2]"))
    om1, om2 = 0.7, 1.3
    sol = solve_torus(g, radii=[1.0, 0.6], mu={"Om1": om1, "Om2": om2}, bias={"b": -0.4})
    th = 2 * np.pi * np.random.default_rng(8).random((300, 2))
    w = torus_w([[0, 1], [2, 3]], [4], 5, [1.0, 0.6], [-0.4], th)
    ss = steady_state(sol, w, np.tile([om1, om2], (len(w), 1)))
    assert np.abs(ss["z"] - sylvester_pi_z(w, om1, om2, a=-0.7)).max() < 1e-10
    assert np.abs(ss["x1"] - (w[:, 0] + w[:, 2] + w[:, 4])).max() < 1e-10
    assert np.abs(ss["u1"] - (om1 * w[:, 1] + om2 * w[:, 3])).max() < 1e-10
    # and it is not the stable plant's steady state (the sign of a matters)
    assert np.abs(ss["z"] - sylvester_pi_z(w, om1, om2, a=0.7)).max() > 0.1


def test_three_tones_and_a_bias_before_them(tmp_path):
    """A bias first, then three tones (one turning the other way, k = -Om3): the Sylvester steady
    state of z' = -a z + x1^2 with x1 = b + w1 + w3 + w5, to 1e-10; three tones start from fewer
    harmonics (5 phases per tone) within the dense Jacobian's limit."""
    text = (
        HEAD
        + """
w5, w6 = sp.symbols("w5 w6", real=True)
Om3 = sp.Symbol("Om3", positive=True)
states = [x1, z]
inputs = [u1]
exo_states = [b, w1, w2, w3, w4, w5, w6]
exo_params = {Om1: (0.5, 0.8), Om2: (1.0, 1.4), Om3: (1.5, 2.0)}
exo_radius = [1.0, 0.5, 0.3]
exo_bias = {b: (-0.5, 0.5)}
params = {a: 0.7}
f = [u1, -a * z + x1**2]
h = [x1 - (b + w1 + w3 + w5)]
s = [0, Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3, -Om3 * w6, Om3 * w5]
"""
    )
    _, g = _derived(tmp_path, "three_tones", text)
    assert g.tones == [[1, 2], [3, 4], [5, 6]] and g.biases == [0]
    om = [0.6, 1.1, 1.7]
    sol = solve_torus(g, radii=[1.0, 0.5, 0.3], mu=dict(zip(["Om1", "Om2", "Om3"], om)))  # b at mid-range: 0
    assert sol.config["n_start"] == 2 and sol.arrays["nodes"].shape[1:] == (9, 9, 9)
    assert np.allclose(sol.arrays["omegas"], [0.6, 1.1, -1.7])
    th = 2 * np.pi * np.random.default_rng(9).random((200, 3))
    w = torus_w([[1, 2], [3, 4], [5, 6]], [0], 7, [1.0, 0.5, 0.3], [0.0], th)
    ss = steady_state(sol, w, np.tile(om, (len(w), 1)))
    S = np.zeros((7, 7))
    for (i, j), o in zip([(1, 2), (3, 4), (5, 6)], [0.6, 1.1, -1.7]):
        S[i, j], S[j, i] = o, -o
    c = np.array([1.0, 1, 0, 1, 0, 1, 0])
    A = S.T + 0.35 * np.eye(7)
    P = solve_sylvester(A, A.T, np.outer(c, c))
    assert np.abs(ss["z"] - np.einsum("ni,ij,nj->n", w, P, w)).max() < 1e-10
    assert np.abs(ss["x1"] - w @ c).max() < 1e-10


def test_one_tone_radius_given_as_a_one_element_list_is_a_number(tmp_path):
    text = (
        SQUARE.replace("exo_radius = [1.0, 0.6]", "exo_radius = [1.0]")
        .replace("exo_states = [w1, w2, w3, w4, b]", "exo_states = [w1, w2, b]")
        .replace("s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3, 0]", "s = [Om1 * w2, -Om1 * w1, 0]")
    )
    text = text.replace("exo_params = {Om1: (0.5, 0.8), Om2: (1.0, 1.4)}", "exo_params = {Om1: (0.5, 0.8)}")
    text = text.replace("h = [x1 - (w1 + w3 + b)]", "h = [x1 - (w1 + b)]")
    path = tmp_path / "one.py"
    path.write_text(textwrap.dedent(text))
    m = load_model(path)
    assert m.exo_radius == 1.0 and m.exo_tones == ((0, 1),) and m.exo_biases == (2,)
