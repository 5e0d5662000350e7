"""Baselines against independent references: Francis (linear), the closed form
(pendulum), each other and the full plant integrated in time (helicopter)."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp
from test_trim_and_exact_models import _francis

from regsym.errors import InputError
from regsym.solution.baseline.disc import solve_disc
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.baseline.taylor import solve_taylor
from regsym.solution.loader import load_solution
from regsym.solution.protocol import steady_state
from regsym.solution.steady import trim


def circle(r, n=40, phase=0.1):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False) + phase
    return np.column_stack([r * np.cos(th), -r * np.sin(th)])


def test_linear_model_orbit_and_taylor_reproduce_francis(derived, gen):
    import importlib.util

    g = gen("linear_mimo")
    m = derived("linear_mimo").model
    spec = importlib.util.spec_from_file_location("lm", m.path)
    assert spec is not None and spec.loader is not None
    lm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lm)
    A, B, P, C, Q = (np.array(getattr(lm, k).xreplace(m.params), dtype=float) for k in "ABPCQ")
    om = 1.1
    Pi, Gam = _francis(A, B, P, C, Q, np.array([[0, om], [-om, 0]]))
    w = circle(1.7)
    exact = np.hstack([w @ Pi.T, w @ Gam.T])
    mu = np.full((len(w), 1), om)
    for sol in (
        solve_orbit(g, radius=1.7, mu={"Omega": om}),
        solve_taylor(g, order=3, mu={"Omega": om}, radius=2),
        solve_disc(g, radius=2.0, mu={"Omega": om}),
    ):
        sig = sol.jet(w, mu)[0]
        assert np.abs(sig - exact).max() < 1e-9, sol.kind


def test_pendulum_orbit_matches_closed_form_and_taylor_error_falls_with_order(gen):
    g = gen("pendulum")
    om, r = 0.8, 1.2
    w = circle(r)
    mu = np.full((len(w), 1), om)
    p = {"g": 9.81, "l": 0.5, "M": 1.2, "b": 0.3}
    u = p["M"] * p["l"] ** 2 * (-(om**2) * w[:, 0] + p["g"] / p["l"] * np.sin(w[:, 0])) + p["b"] * om * w[:, 1]
    exact = np.column_stack([w[:, 0], om * w[:, 1], u])
    orb = solve_orbit(g, radius=r, mu={"Omega": om})
    assert np.abs(orb.jet(w, mu)[0] - exact).max() < 1e-9
    disc = solve_disc(g, radius=1.5, mu={"Omega": om})
    assert np.abs(disc.jet(w, mu)[0] - exact).max() < 1e-9
    errors = []
    for n in (1, 3, 5, 7):
        tay = solve_taylor(g, order=n, mu={"Omega": om}, radius=r)
        errors.append(np.abs(tay.jet(w, mu)[0] - exact).max())
    # sin(w1) truncated after w1^n: error about (g/l) M l^2 r^(n+2)/(n+2)!
    assert all(b < a / 5 for a, b in zip(errors, errors[1:])), errors
    bound = p["g"] * p["M"] * p["l"] * r**9 / 362880 * 1.5
    assert errors[-1] < bound


def test_helicopter_trim_is_the_same_for_every_method(gen):
    g = gen("helicopter")
    t = trim(g, {"Omega": 0.5})
    ref = np.array([t["pi_phi"], t["pi_theta"], t["c_b"]])
    tay = solve_taylor(g, order=3, mu={"Omega": 0.5})
    assert np.abs(tay.jet(np.zeros((1, 2)), np.array([[0.5]]))[0][0] - ref).max() < 1e-15
    # the orbit's mean over a shrinking circle tends to the trim (quadratically in r)
    small = solve_orbit(g, radius=1e-3, mu={"Omega": 0.5})
    assert np.abs(small.arrays["nodes"].mean(axis=1) - ref).max() < 1e-8


@pytest.fixture(scope="module")
def heli_orbit_05(gen):
    return solve_orbit(gen("helicopter"), radius=0.5, mu={"Omega": 0.5})


def test_helicopter_taylor_and_orbit_agree_and_disagree_more_with_radius(gen, heli_orbit_05):
    g = gen("helicopter")
    tay = solve_taylor(g, order=7, mu={"Omega": 0.5}, radius=6)
    w = circle(0.5)
    mu = np.full((len(w), 1), 0.5)
    assert np.abs(tay.jet(w, mu)[0] - heli_orbit_05.jet(w, mu)[0]).max() < 1e-8
    gaps = []
    for r in (1.0, 3.0, 6.0):
        orb = solve_orbit(g, radius=r, mu={"Omega": 0.5})
        gaps.append(np.abs(tay.jet(circle(r), mu)[0] - orb.jet(circle(r), mu)[0]).max())
    assert gaps[0] < gaps[1] < gaps[2]


def test_helicopter_orbit_quality_and_symmetry(gen, heli_orbit_05):
    g = gen("helicopter")
    orb = solve_orbit(g, radius=3.0, mu={"Omega": 1.0})
    assert orb.metrics["residual_offgrid"] < 1e-10 and orb.metrics["residual_nodes"] < 1e-10
    # w1 is the only exogenous input (through k = m (Omega^2 w1 + g)) and the rows are
    # autonomous in the phase, so time reversal (w1, w2) -> (w1, -w2) maps the steady
    # state to itself with the first derivatives' signs flipped: sigma is even in w2.
    w = circle(3.0, phase=0.37)
    mu = np.ones((len(w), 1))
    s_plus = orb.jet(w, mu)
    s_minus = orb.jet(w * np.array([1, -1]), mu)
    assert np.abs(s_plus[0] - s_minus[0]).max() < 1e-11
    assert np.abs(s_plus[1] + s_minus[1]).max() < 1e-11


def test_orbit_feedforward_keeps_open_loop_plant_on_the_manifold(gen):
    """Integrate the full 12-state plant with u = c(w(t)) from x(0) = pi(w(0)) for one period."""
    g = gen("helicopter")
    R, om = 2.25, 0.75
    orb = solve_orbit(g, radius=R, mu={"Omega": om})
    meta = g.meta
    mu = np.array([[om]])

    def pi_c(w):
        ss = steady_state(orb, w[None, :], mu)
        return (np.array([ss[n][0] for n in meta["states"]]), np.array([ss[n][0] for n in meta["inputs"]]))

    def rhs(t, z):
        x, w = z[:12], z[12:]
        w = w * (R / np.hypot(*w))  # stay exactly on the orbit against integrator drift
        _, u = pi_c(w)
        T = lambda a: torch.tensor(a, dtype=torch.float64)  # noqa: E731
        fx = g.torch.dynamics(T(x), T(u), T(w), T(mu[0])).numpy()
        sw = g.torch.exo_field(T(w), T(mu[0])).numpy()
        return np.concatenate([fx, sw])

    w0 = np.array([R, 0.0])
    x0, _ = pi_c(w0)
    sol = solve_ivp(
        rhs,
        (0, 2 * np.pi / om),
        np.concatenate([x0, w0]),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        dense_output=False,
        t_eval=np.linspace(0, 2 * np.pi / om, 60),
    )
    x, w = sol.y[:12].T, sol.y[12:].T
    e = g.torch.output(torch.tensor(x), torch.tensor(w), torch.full((len(w), 1), om, dtype=torch.float64)).numpy()
    assert np.abs(e).max() < 1e-7


def test_solution_folder_roundtrip_and_errors(gen, heli_orbit_05, tmp_path):
    folder = heli_orbit_05.save(tmp_path / "orb")
    back = load_solution(folder)
    w = circle(0.5)
    mu = np.full((len(w), 1), 0.5)
    assert np.array_equal(back.jet(w, mu)[0], heli_orbit_05.jet(w, mu)[0])
    assert not back.valid(circle(1.0), mu).any()
    (folder / "arrays.npz").write_bytes((folder / "arrays.npz").read_bytes()[:50])
    with pytest.raises(InputError, match="truncated"):
        load_solution(folder)
    meta = json.loads((folder / "solution.json").read_text())
    meta["code_hash"] = "0" * 64
    (folder / "solution.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="changed since"):
        load_solution(folder)
    with pytest.raises(InputError, match="no such"):
        load_solution(tmp_path / "nothing")


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "regsym", *args], capture_output=True, text=True)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["baseline", "helicopter", "--method", "spline", "--set", "Omega=1", "--out", "X"], "unknown method"),
        (["baseline", "helicopter", "--method", "orbit", "--radius", "1", "--out", "X"], "Omega"),
        (
            ["baseline", "helicopter", "--method", "orbit", "--radius", "0", "--set", "Omega=1", "--out", "X"],
            "positive",
        ),
        (
            ["baseline", "helicopter", "--method", "taylor", "--order", "0", "--set", "Omega=1", "--out", "X"],
            "positive integer",
        ),
        (
            ["baseline", "helicopter", "--method", "taylor", "--order", "x", "--set", "Omega=1", "--out", "X"],
            "positive integer",
        ),
    ],
)
def test_baseline_bad_input_exit_2(args, needle, tmp_path):
    r = _cli(*[a if a != "X" else str(tmp_path / "out") for a in args])
    assert r.returncode == 2 and needle in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_orbit_refuses_non_harmonic_exosystem(tmp_path, monkeypatch):
    """derive refuses a ramp exosystem (regsym.symbolic.model); the orbit's own check stays, for generated
    code made without that check."""
    import textwrap

    import regsym.symbolic.model
    from regsym.errors import ModelError
    from regsym.symbolic.codegen import write_generated
    from regsym.symbolic.derive import derive
    from regsym.symbolic.generated import load_generated
    from regsym.symbolic.model import load_model

    p = tmp_path / "ramp.py"
    p.write_text(
        textwrap.dedent("""
        import sympy as sp
        x1 = sp.Symbol("x1"); u1 = sp.Symbol("u1"); w1, w2 = sp.symbols("w1 w2"); a = sp.Symbol("a")
        states = [x1]; inputs = [u1]; exo_states = [w1, w2]; params = {a: 1.0}
        f = [-a * x1 + u1]; h = [x1 - w1]; s = [w2, 0 * w1]
    """)
    )
    with pytest.raises(ModelError, match="is not a tone") as info:
        load_model(p)
    assert info.value.item == "s" and str(p) in str(info.value)
    monkeypatch.setattr(regsym.symbolic.model, "_check_exosystem", lambda *a: (((0, 1),), ()))
    write_generated(derive(load_model(p)), root=tmp_path / "gen")
    g = load_generated(p, root=tmp_path / "gen")
    with pytest.raises(InputError, match="not harmonic"):
        solve_orbit(g, radius=1.0)


@pytest.mark.slow
def test_eval_cli_reports_every_name_and_invalid_points(heli_orbit_05, tmp_path):
    folder = heli_orbit_05.save(tmp_path / "orb")
    pts = tmp_path / "p.csv"
    pts.write_text("w1,w2,Omega\n0.5,0,0.5\n1.0,0,0.5\n")
    r = _cli("eval", str(folder), "--points", str(pts), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    p0, p1 = out["points"]
    for n in [
        "px",
        "py",
        "pz",
        "vx",
        "vy",
        "vz",
        "phi",
        "theta",
        "psi",
        "wx",
        "wy",
        "wz",
        "u_TM",
        "u_TT",
        "u_a",
        "u_b",
        "feasible",
        "w1",
        "w2",
        "Omega",
    ]:
        assert n in p0
    assert p0["valid"] and p0["feasible"] and p0["pz"] == pytest.approx(0.5)
    assert not p1["valid"] and p1["phi"] is None and "outside" in p1["reason"]
    bad = tmp_path / "b.csv"
    bad.write_text("w1,Omega\n1,1\n")
    r = _cli("eval", str(folder), "--points", str(bad), "--json")
    assert r.returncode == 2 and "w2" in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("om", [0.5, 1.0])
def test_helicopter_disc_agrees_with_orbit(gen, om):
    g = gen("helicopter")
    disc = solve_disc(g, radius=6.0, mu={"Omega": om})
    assert disc.metrics["converged"]
    for r in (1.0, 2.2, 3.0, 6.0):
        orb = solve_orbit(g, radius=r, mu={"Omega": om})
        w = circle(r)
        mu = np.full((len(w), 1), om)
        got, ref = disc.jet(w, mu), orb.jet(w, mu)
        for k in range(3):
            assert np.abs(got[k] - ref[k]).max() < 1e-7, (r, k)


def test_orbit_without_feasible_steady_state_exits_3(tmp_path):
    # at Omega = 1.5 the required vertical acceleration Omega^2 r exceeds g beyond r = 4.36:
    # the main-rotor thrust would have to become negative
    r = _cli(
        "baseline",
        "helicopter",
        "--method",
        "orbit",
        "--radius",
        "6",
        "--set",
        "Omega=1.5",
        "--out",
        str(tmp_path / "o"),
    )
    assert r.returncode == 3 and "u_TM" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()
