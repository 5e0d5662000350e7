"""The Taylor series for exosystems of several tones and biases, against steady states computed
independently: the Sylvester equation of a zero dynamics driven by the square of a two-tone signal
plus a bias (polynomial: the series of degree 2 is exact), the same plant non-minimum phase, and
torus collocation (another method) where the steady state is not polynomial."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_torus import PRODUCT, SQUARE, _derived, sylvester_pi_z

from regsym.errors import NumericalError, OptionError
from regsym.solution.baseline.monomials import count, exponents, lie_matrix, monomials
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.baseline.torus import solve_torus, torus_w
from regsym.solution.protocol import steady_state

MU = {"Om1": 0.6, "Om2": 1.1}


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    return _derived(tmp_path_factory.mktemp("square"), "two_tone_square", SQUARE)


def _in_product(n, radii, bias=None, seed=0):
    """n points drawn in the product of the discs (and the bias range), [n, 4 or 5]."""
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.random((n, 2))) * radii
    th = 2 * np.pi * rng.random((n, 2))
    cols = [r[:, 0] * np.cos(th[:, 0]), -r[:, 0] * np.sin(th[:, 0])]
    cols += [r[:, 1] * np.cos(th[:, 1]), -r[:, 1] * np.sin(th[:, 1])]
    if bias is not None:
        cols.append(rng.uniform(*bias, size=n))
    return np.column_stack(cols)


def test_monomial_basis_and_lie_matrix_are_exact():
    """The basis counts C(d + nw - 1, nw - 1) monomials; the Lie matrix of w' = S w maps a
    polynomial's coefficients to those of its derivative along the flow (checked by finite
    differences of p(exp(S t) w) at random points, independently of the construction)."""
    from scipy.linalg import expm

    assert [count(4, d) for d in range(4)] == [1, 4, 10, 20] and len(exponents(5, 3)) == 35
    S = np.zeros((5, 5))
    S[0, 1], S[1, 0], S[2, 3], S[3, 2] = 0.7, -0.7, 1.3, -1.3
    rng = np.random.default_rng(4)
    w = rng.normal(size=(20, 5))
    for d in (1, 3, 4):
        import torch

        c = rng.normal(size=count(5, d))
        Lc = lie_matrix(d, S) @ c

        def p(x, coef=c, d=d):
            return monomials(torch.as_tensor(x), d).numpy() @ coef

        h = 1e-4
        fd = (p(w @ expm(S * h).T) - p(w @ expm(-S * h).T)) / (2 * h)
        assert np.abs(monomials(torch.as_tensor(w), d).numpy() @ Lc - fd).max() < 1e-6 * (1 + np.abs(fd).max())


def test_two_tones_and_a_bias_give_the_sylvester_steady_state(square):
    """Degree 2 is the steady state's whole series (pi_z = w^T P w, scipy's Bartels-Stewart): the
    series is exact to round-off on the product of discs and the bias range, every state and the
    input, its further degrees zero, and valid there."""
    _, g = square
    sol = solve_taylor(g, order=3, mu=MU)
    assert sol.arrays["radius"].tolist() == [1.0, 0.6] and sol.arrays["bias_lo"].tolist() == [-0.5]
    w = _in_product(400, [1.0, 0.6], bias=(-0.5, 0.5))
    mu = np.tile([0.6, 1.1], (len(w), 1))
    ss = steady_state(sol, w, mu)
    assert np.abs(ss["z"] - sylvester_pi_z(w, 0.6, 1.1)).max() < 1e-12
    assert np.abs(ss["x1"] - (w[:, 0] + w[:, 2] + w[:, 4])).max() < 1e-12
    assert np.abs(ss["u1"] - (0.6 * w[:, 1] + 1.1 * w[:, 3])).max() < 1e-12
    assert max(np.abs(sol.arrays[f"sig_{d}"]).max() for d in (3, 4, 5)) < 1e-12
    assert sol.valid(w, mu).all() and sol.region().radius is None
    outside = w[:3].copy()
    outside[0, 0], outside[1, 2], outside[2, 4] = 1.05, 0.62, 0.55  # tone 1, tone 2, the bias beyond the domain
    assert not sol.valid(outside, mu[:3]).any()
    assert all("outside" in r for r in sol.invalid_reason(outside, mu[:3]))


def test_a_non_minimum_phase_plant_tracking_two_tones(tmp_path):
    """z' = +a z + x1^2 (the zero dynamics unstable): the bounded steady state, the Sylvester solution
    with -a (scipy), not the stable plant's."""
    _, g = _derived(tmp_path, "two_tone_nmp", SQUARE.replace("f = [u1, -a * z + x1**2]", "f = [u1, a * z + x1**2]"))
    sol = solve_taylor(g, order=2, mu={"Om1": 0.7, "Om2": 1.3})
    w = _in_product(300, [1.0, 0.6], bias=(-0.5, 0.5), seed=3)
    ss = steady_state(sol, w, np.tile([0.7, 1.3], (len(w), 1)))
    assert np.abs(ss["z"] - sylvester_pi_z(w, 0.7, 1.3, a=-0.7)).max() < 1e-12
    assert np.abs(ss["z"] - sylvester_pi_z(w, 0.7, 1.3, a=0.7)).max() > 0.1


def test_a_steady_state_that_is_not_polynomial_matches_torus_collocation(tmp_path):
    """pi_x = w1 w3, u through sin(pi_x): the series of order 9 against torus collocation on a torus
    inside its domain, every state and the input, within twice its own error estimate; valid there
    (the estimate within tol) and as accurate as it says."""
    _, g = _derived(tmp_path, "two_tone_product", PRODUCT)
    sol = solve_taylor(g, order=9, mu=MU, warn=False)
    radii = [0.72, 0.48]
    tor = solve_torus(g, radii=radii, mu=MU)
    th = 2 * np.pi * np.random.default_rng(5).random((200, 2))
    w = torus_w([[0, 1], [2, 3]], [], 4, radii, [], th)
    mu = np.tile([0.6, 1.1], (len(w), 1))
    a, b = steady_state(sol, w, mu), steady_state(tor, w, mu)
    names = g.meta["states"] + g.meta["inputs"]
    err = np.max([np.abs(a[n] - b[n]) / np.maximum(1, np.abs(b[n])) for n in names], axis=0)
    est = sol.error_estimate(w, mu)
    assert est is not None and np.all(err <= 2 * est + 1e-12), (err.max(), est.max())
    assert 1e-7 < err.max() < 1e-4  # not polynomial: a truncation error, and the estimate sees it
    assert sol.valid(w, mu).all()
    # at order 5 the estimate is above tol there: refused, with the reason
    low = solve_taylor(g, order=5, mu=MU, warn=False)
    assert not low.valid(w[:5], mu[:5]).any()
    assert all("above the tolerance" in r or "beyond" in r for r in low.invalid_reason(w[:5], mu[:5]))


def test_a_combination_of_the_tones_on_a_transmission_zero_is_refused_by_name(tmp_path):
    """x1'' = -x1 + z, z' = u1 (a zero at 1 rad/s) tracking w1 w3 at Om1 + Om2 = 1: degree 2 has no
    solution, refused naming the harmonic [1, 1]."""
    from test_torus import RESONANT

    text = RESONANT
    _, g = _derived(tmp_path, "resonant", text)
    with pytest.raises(NumericalError, match=r"degree-2 .*harmonic \[1, 1\]") as exc:
        solve_taylor(g, order=3, mu={"Om1": 0.4, "Om2": 0.6})
    assert "1 rad/s" in str(exc.value)
    # off the zero (no n.Om = 1 with |n| <= 5, the degrees order 3 computes): solved
    solve_taylor(g, order=3, mu={"Om1": 0.45, "Om2": 0.7}, warn=False)


def test_radii_not_one_per_tone_are_refused(square):
    _, g = square
    for radius in (0.5, [1.0], [1.0, 0.0], [1.0, float("nan")]):
        with pytest.raises(OptionError, match="radius"):
            solve_taylor(g, order=2, mu=MU, radius=radius)


def test_baseline_and_eval_commands_on_a_model_of_two_tones_and_a_bias(square, tmp_path):
    """`regsym baseline MODEL --method taylor --radius R1,R2` on a model of two tones and a bias;
    `regsym eval` loads the folder and gives the closed form, valid inside the product and not
    beyond a radius."""
    path, _ = square
    env = {**os.environ, "REGSYM_GENERATED": str(path.parent / "gen")}
    out = tmp_path / "taylor"
    cmd = [sys.executable, "-m", "regsym", "baseline", str(path), "--method", "taylor", "--order", "2"]
    cmd += ["--radius", "1.0,0.6", "--set", "Om1=0.6", "--set", "Om2=1.1", "--out", str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["kind"] == "taylor"
    pts = tmp_path / "pts.csv"
    pts.write_text("w1,w2,w3,w4,b,Om1,Om2\n0.8,0,0.5,0,0.3,0.6,1.1\n0,0.5,0,0.6,-0.5,0.6,1.1\n0,0,0.7,0,0,0.6,1.1\n")
    run = subprocess.run(
        [sys.executable, "-m", "regsym", "eval", str(out), "--points", str(pts), "--json"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    points = json.loads(run.stdout)["points"]
    assert [p["valid"] for p in points] == [True, True, False]
    assert abs(points[0]["x1"] - 1.6) < 1e-12 and abs(points[1]["u1"] - (0.6 * 0.5 + 1.1 * 0.6)) < 1e-12
    assert "outside" in points[2]["reason"]  # eval loaded the folder: its layout checked


def test_helicopter_on_a_two_wave_deck_against_torus_collocation(gen):
    """The shipped helicopter_sea (12 states, 4 inputs, reduced to 3 unknowns): Taylor of order 7 on
    the product of the 2 m and 1 m discs against torus collocation on tori inside it, every state
    and input, within twice its own estimate's largest value on the torus, and valid there at the
    default tol."""
    g = gen("helicopter_sea")
    mu = {"Om1": 0.6, "Om2": 1.1}
    sol = solve_taylor(g, order=7, mu=mu)
    names = g.meta["states"] + g.meta["inputs"]
    for radii in ([1.0, 0.5], [2.0, 1.0]):
        tor = solve_torus(g, radii=radii, mu=mu)
        w = torus_w([[0, 1], [2, 3]], [], 4, radii, [], 2 * np.pi * np.random.default_rng(1).random((100, 2)))
        m = np.tile([0.6, 1.1], (len(w), 1))
        a, b = steady_state(sol, w, m), steady_state(tor, w, m)
        err = np.max([np.abs(a[n] - b[n]) / np.maximum(1, np.abs(b[n])) for n in names], axis=0)
        est = sol.error_estimate(w, m)
        # the estimate holds on the torus (what valid() judges a point by), not at each of its phases
        assert est is not None and err.max() <= 2 * est.max() and err.max() < 1e-6, (radii, err.max(), est.max())
        assert sol.valid(w, m).all()


def test_compare_a_series_of_several_tones_with_torus_collocation(square):
    """`compare` places points on both Solutions' regions (the product's tori, the torus') and
    groups them by what the flow keeps (each tone's radius, each bias): the exact series and the
    torus agree to round-off on the torus, the only place both are defined."""
    from regsym.solution.compare import compare, markdown

    _, g = square
    series = solve_taylor(g, order=2, mu=MU)
    tor = solve_torus(g, radii=[1.0, 0.6], mu=MU, bias={"b": 0.25})
    out = compare(series, tor)
    assert out["points"] >= 256 and max(e["max"] for e in out["error"].values()) < 1e-11
    assert [(o["radii"], o["bias"]) for o in out["by_orbit"]] == [([1.0, 0.6], [0.25])]
    assert "radii, biases" in markdown(out)
    w, _ = series.reference_points()
    assert series.in_domain(w, np.tile([0.6, 1.1], (len(w), 1))).all() and len(w) == 16 * 3 * 64


ONE_TONE_AND_A_BIAS = (
    SQUARE.replace("exo_states = [w1, w2, w3, w4, b]", "exo_states = [w1, w2, b]")
    .replace("exo_radius = [1.0, 0.6]", "exo_radius = [1.0]")
    .replace("h = [x1 - (w1 + w3 + b)]", "h = [x1 - (w1 + b)]")
    .replace("s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3, 0]", "s = [Om1 * w2, -Om1 * w1, 0]")
    .replace("exo_params = {Om1: (0.5, 0.8), Om2: (1.0, 1.4)}", "exo_params = {Om1: (0.5, 0.8)}")
)


def _pi_z(w, S, c, a=0.7):
    """pi_z = w^T P w for z' = -a z + (c.w)^2 on w' = S w: (S^T + a/2) P + P (S + a/2) = c c^T (scipy)."""
    from scipy.linalg import solve_sylvester

    A = S.T + 0.5 * a * np.eye(len(S))
    return np.einsum("ni,ij,nj->n", w, solve_sylvester(A, A.T, np.outer(c, c)), w)


@pytest.mark.parametrize("bias", [(-0.5, 0.5), (0.2, 0.7), (0.3, 0.3)])  # about 0, away from 0, fixed
def test_one_tone_and_a_bias_whatever_its_range(tmp_path, bias):
    """Three exosystem states (one tone, one bias): exact against the Sylvester solution for a bias
    range about 0, one that does not reach 0, and a fixed bias (lo = hi); its arrays pass the
    layout check a loaded folder gets."""
    text = ONE_TONE_AND_A_BIAS.replace("exo_bias = {b: (-0.5, 0.5)}", f"exo_bias = {{b: {bias}}}")
    _, g = _derived(tmp_path, "tone_and_bias", text)
    sol = solve_taylor(g, order=2, mu={"Om1": 0.6})
    sol.check_arrays("test")
    rng = np.random.default_rng(1)
    r, th = np.sqrt(rng.random(200)), 2 * np.pi * rng.random(200)
    w = np.column_stack([r * np.cos(th), -r * np.sin(th), rng.uniform(*bias, size=200)])
    S = np.zeros((3, 3))
    S[0, 1], S[1, 0] = 0.6, -0.6
    mu = np.full((len(w), 1), 0.6)
    ss = steady_state(sol, w, mu)
    assert np.abs(ss["z"] - _pi_z(w, S, np.array([1.0, 0.0, 1.0]))).max() < 1e-12
    assert sol.valid(w, mu).all()


def test_a_several_tone_series_with_missing_or_wrong_arrays_is_refused(square):
    from regsym.errors import InputError

    _, g = square
    sol = solve_taylor(g, order=2, mu=MU)
    for change in ({"bias_lo": None}, {"radius": np.array([1.0])}, {"omega": np.array([0.6, 1.2])}):
        arrays = dict(sol.arrays)
        for k, v in change.items():
            if v is None:
                del arrays[k]
            else:
                arrays[k] = v
        bad = type(sol)(gen=g, formulation=sol.formulation, arrays=arrays, config=sol.config)
        with pytest.raises(InputError):
            bad.check_arrays("test")


def test_torus_with_a_tone_at_rest_is_the_other_tones_steady_state(square):
    """A radius of 0: the torus of the other tone; the Sylvester steady state there."""
    _, g = square
    sol = solve_torus(g, radii=[1.0, 0.0], mu=MU, bias={"b": 0.2})
    th = 2 * np.pi * np.random.default_rng(3).random((50, 2))
    w = torus_w([[0, 1], [2, 3]], [4], 5, [1.0, 0.0], [0.2], th)
    ss = steady_state(sol, w, np.tile([0.6, 1.1], (len(w), 1)))
    assert np.abs(ss["z"] - sylvester_pi_z(w, 0.6, 1.1)).max() < 1e-10


SMALL_PINN = {
    "network": {"hidden": [16, 16]},
    "sampling": {"n_samples": 600},
    "optim": {"method": "mlp", "epochs": 2, "lm_iterations": 40, "lm_polish_iterations": 0},
    "validation": {"n_torus": 2},
}


def test_a_pinn_over_two_tones_and_a_bias_is_validated_on_tori(square, tmp_path):
    """`train` on a model of two tones and a bias: the operator over (w1..w4, b, Om1, Om2) trained on
    the product of discs x bias range x frequency box, its error map on a grid of tori (torus
    collocation at each node: every tone's radius 0 and R, the bias's ends, each frequency's ends).
    At random points of the domain its estimate bounds its error against the Sylvester steady
    state, so no point is valid where the error is above tol, whatever the tol."""
    import torch

    from regsym.solution.pinn.config import TrainConfig
    from regsym.solution.pinn.train import train

    _, g = square
    torch.manual_seed(0)
    sol = train(g, TrainConfig.from_mapping(SMALL_PINN, "test"), out=tmp_path / "pinn")
    emap = sol.metrics["error_map"]
    assert emap["kind"] == "torus" and emap["refined"]["base_nodes"] == 32
    assert sol.metrics["validation"]["nodes_with_reference"] == 32
    assert sol.region().radius is None and sol.training_points() is None
    sol.check_arrays("test")
    from regsym.solution.pinn.health import divergence

    assert divergence(sol) is None  # what `regsym train` asks of every training before it exits
    rng = np.random.default_rng(9)
    w = _in_product(400, [1.0, 0.6], bias=(-0.5, 0.5), seed=9)
    mu = np.column_stack([rng.uniform(0.5, 0.8, 400), rng.uniform(1.0, 1.4, 400)])
    ss = steady_state(sol, w, mu)
    z = np.array([sylvester_pi_z(w[i : i + 1], *mu[i])[0] for i in range(len(w))])
    err = np.max(
        [
            np.abs(ss["z"] - z) / np.maximum(1, np.abs(z)),
            np.abs(ss["x1"] - (w[:, 0] + w[:, 2] + w[:, 4])),
            np.abs(ss["u1"] - (mu[:, 0] * w[:, 1] + mu[:, 1] * w[:, 3])),
        ],
        axis=0,
    )
    est = sol.error_estimate(w, mu)
    assert est is not None and np.all(np.isfinite(est))
    assert np.all(err <= est), (err.max(), est.min())  # an upper bound everywhere: never valid where wrong
    for tol in (0.5 * est.min(), 1.01 * est.max()):
        sol.tol = tol
        assert np.array_equal(sol.valid(w, mu), est <= tol)
    outside = w[:1].copy()
    outside[0, 0] = 1.2
    assert not sol.valid(outside, mu[:1])[0] and "outside" in sol.invalid_reason(outside, mu[:1])[0]
    # a map that would certify more than it measured is refused on load: an axis dropped (its
    # points would be judged by the others'), the safety factor lowered, a kink moved off the nodes
    import copy

    from regsym.errors import InputError

    for tamper in (
        lambda m: m.update(axes=m["axes"][:-1]),
        lambda m: m.update(safety=1e-9),
        lambda m: m.update(kinks=[[0.3, 0.3, 0.0, 0.5, 1.0]]),
        lambda m: m["axes"][0].__setitem__(-1, 2.0),
    ):
        bad = copy.deepcopy(sol.metrics["error_map"])
        tamper(bad)
        sol.metrics["error_map"] = bad
        with pytest.raises(InputError, match="error_map"):
            sol.check_arrays("test")
        sol.metrics["error_map"] = emap
    # its C export: the same regulator (every state and input) at the same points
    from regsym.export import export
    from regsym.export.c_library import CRegulator, build_shared_library

    lib_dir = export(sol, tmp_path / "c", "c")
    build_shared_library(lib_dir, flags=("-O2",))
    pi_c, c_c, bad = CRegulator(lib_dir).regulator(w[:50], mu[:50])
    got = steady_state(sol, w[:50], mu[:50])
    pi_t, c_t = (np.stack([got[k] for k in g.meta[part]], 1) for part in ("states", "inputs"))
    assert bad == 0 and np.abs(pi_c - pi_t).max() < 1e-12 and np.abs(c_c - c_t).max() < 1e-12
    # against a series at one mu: the points of both regions where both are defined
    from regsym.solution.compare import compare

    out = compare(sol, solve_taylor(g, order=2, mu=MU))
    assert out["points"] == 16 * 3 * 64 and all(o["mu"] == [0.6, 1.1] for o in out["by_orbit"])
    assert out["error"]["z"]["max"] <= float(np.max(est)) * 10  # the network's error, no larger than its map says


def test_one_tone_and_a_bias_trains_on_its_product_and_a_fixed_bias_has_one_map_value(tmp_path):
    """The training points of one tone and a bias (its radius a number in the manifest) lie in the
    disc and the range, a share on the circle; a bias fixed at one value is one axis value of the
    torus map, and a base grid above the limit is refused before anything is trained."""
    from regsym.errors import InputError
    from regsym.solution.pinn.config import Sampling, TrainConfig
    from regsym.solution.pinn.sampling import training_set
    from regsym.solution.pinn.train import train
    from regsym.solution.torus_map import map_axes

    _, g = _derived(tmp_path, "tone_and_bias", ONE_TONE_AND_A_BIAS)
    w, mu, info = training_set(g, "general", Sampling(n_samples=200, margin=0.0, extend=0.0))
    r = np.hypot(w[:, 0], w[:, 1])
    assert info["radius"] == [1.0] and r.max() <= 1 + 1e-12 and np.sum(np.isclose(r, 1.0)) >= 15
    assert np.all((w[:, 2] >= -0.5) & (w[:, 2] <= 0.5)) and np.all((mu >= 0.5) & (mu <= 0.8))
    # the default sample reaches 5 % past every edge: the disc, the bias range, the mu range
    w, mu, info = training_set(g, "general", Sampling(n_samples=200, margin=0.0))
    r = np.hypot(w[:, 0], w[:, 1])
    assert info["radius"] == [1.0] and np.sum(np.isclose(r, 1.05)) >= 15 and r.max() <= 1.05 + 1e-12
    assert np.abs(w[:, 2]).max() > 0.5 and np.all(np.abs(w[:, 2]) <= 0.55 + 1e-12)
    assert mu.min() < 0.5 and mu.max() > 0.8 and np.all((mu >= 0.485 - 1e-12) & (mu <= 0.815 + 1e-12))
    axes, names = map_axes(g, [1.0], [0.3], [0.3], [0.5], [0.8])
    assert names == ["|(w1, w2)|", "b", "Om1"] and axes[1] == [0.3] and axes[0] == [0.0, 0.5, 1.0]
    with pytest.raises(InputError, match="validation.n_torus"):
        train(g, TrainConfig.from_mapping({"validation": {"n_torus": 11}}, "test"))
