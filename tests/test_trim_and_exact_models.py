"""Trim against the paper and against the full equations; the linear model against
Francis' equations solved by linear algebra; the pendulum against its closed form."""

import json
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp
import torch
from references import francis as _francis  # noqa: F401  (test_baselines imports it from here)
from references import linear_mimo_matrices, reference
from scipy.optimize import fsolve

from regsym.symbolic.derive import jet_symbol


def test_cli_trim_reproduces_paper_values():
    out = subprocess.run(
        [sys.executable, "-m", "regsym", "trim", "helicopter", "--json"], capture_output=True, text=True, check=True
    )
    t = json.loads(out.stdout)
    # the paper: phi = 0.044, theta = 0.018, u_b = 0.0061 (two significant digits)
    assert round(t["phi"], 3) == 0.044 and round(t["theta"], 3) == 0.018 and round(t["u_b"], 4) == 0.0061
    for name in ["px", "py", "pz", "vx", "vy", "vz", "psi", "wx", "wy", "wz", "u_TM", "u_TT", "u_a", "feasible"]:
        assert name in t
    assert t["feasible"] is True


def _full_trim(eqs, params):
    """Hover from the 15 full rows at w = 0 (jets zero), psi = 0, by scipy."""
    m = eqs.model
    unknowns = [x for x in m.states if str(x) != "psi"] + list(m.inputs)
    sub = {jet_symbol(x, 1): 0 for x in m.states}
    sub.update({w: 0 for w in m.exo_states})
    sub[next(x for x in m.states if str(x) == "psi")] = 0
    sub.update({next(iter(m.exo_params)): 0.8})
    rows = [sp.sympify(r).xreplace(sub).xreplace(params) for r in eqs.full_rows]
    f = sp.lambdify(unknowns, rows, "numpy")
    x0 = np.zeros(len(unknowns))
    x0[-4:-2] = [48.0, 2.0]
    sol, info, ier, msg = fsolve(lambda z: f(*z), x0, full_output=True, xtol=1e-13)
    assert np.abs(f(*sol)).max() < 1e-10, msg
    return dict(zip(map(str, unknowns), sol))


def test_trim_equals_full_equations_solution_and_printed_sign_breaks_it(derived, gen):
    from regsym.solution.steady import trim

    eqs = derived("helicopter")
    params = dict(eqs.model.params)
    full = _full_trim(eqs, params)
    t = trim(gen("helicopter"))
    for k in ("phi", "theta", "u_b", "u_TM", "u_TT", "u_a"):
        assert t[k] == pytest.approx(full[k], abs=1e-10)
    # the paper's printed rotor torque Q_M = c T^1.5 - D_M misses the reported trim
    d_mq = next(p for p in params if str(p) == "D_MQ")
    params[d_mq] = -params[d_mq]
    printed = _full_trim(eqs, params)
    assert round(printed["phi"], 3) != 0.044 and round(printed["u_b"], 4) != 0.0061


def test_linear_model_general_residual_linear_solve_equals_francis(derived, gen):
    eqs = derived("linear_mimo")
    m = eqs.model
    A, B, P, C, Q = linear_mimo_matrices()  # the model file's own matrices, for the independent solve
    om = 0.9
    S = np.array([[0, om], [-om, 0]])
    Pi, Gam = _francis(A, B, P, C, Q, S)

    # regsym's generated residual is affine in the coefficients K of sigma(w) = K w:
    # build the linear system from evaluations and solve it plainly.
    g = gen("linear_mimo")
    res = g.torch.general_residual
    n, mm = len(m.states), len(m.inputs)
    k = n + mm
    W = torch.tensor(np.random.default_rng(0).normal(size=(6, 2)))
    mu = torch.full((6, 1), om, dtype=torch.float64)
    s_w = g.torch.exo_field(W, mu)

    def residual(Kflat):
        K = Kflat.reshape(k, 2)
        sig = W @ K.T
        d1 = s_w @ K.T
        return res(sig, d1, torch.zeros_like(sig), W, mu).reshape(-1)

    K0 = torch.zeros(2 * k, dtype=torch.float64)
    b = residual(K0)
    M = torch.func.jacrev(residual)(K0)
    K = torch.linalg.lstsq(M, -b).solution.reshape(k, 2).numpy()
    assert np.abs(K[:n] - Pi).max() < 1e-12
    assert np.abs(K[n:] - Gam).max() < 1e-12


def test_pendulum_closed_form_zeroes_generated_residual(gen):
    g = gen("pendulum")
    rng = np.random.default_rng(1)
    W = rng.uniform(-1.5, 1.5, (50, 2))
    om = rng.uniform(0.25, 1.5, (50, 1))
    ref = reference("pendulum", W, om)
    W, om = torch.tensor(W), torch.tensor(om)
    w1, w2, O = W[:, 0], W[:, 1], om[:, 0]
    sig = torch.tensor(np.column_stack([ref["theta"], ref["omega"], ref["u_tau"]]))
    dth, domg = O * w2, -(O**2) * w1
    d1 = torch.stack([dth, domg, torch.zeros_like(O)], -1)
    d2 = torch.stack([domg, O**2 * (-O * w2), torch.zeros_like(O)], -1)
    r = g.torch.general_residual(sig, d1, d2, W, om)
    assert r.abs().max() < 1e-12
    wrong = g.torch.general_residual(sig * 1.01, d1, d2, W, om)
    assert wrong.abs().max() > 1e-3
