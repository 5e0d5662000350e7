"""The helicopter's reduced regulator equations against the full model and the paper.

Independent of the derivation's own Lie-derivative code: the Lie derivative of
the reconstruction is taken here by differentiating along a curve in time.
"""

import numpy as np
import pytest
import sympy as sp
from scipy.optimize import newton

from regsym.symbolic.derive import jet_symbol

RNG = np.random.default_rng(7)


@pytest.fixture(scope="module")
def heli(derived):
    eqs = derived("helicopter")
    m = eqs.model
    red = eqs.reduced
    t = sp.Symbol("t", real=True)
    Om = next(iter(m.exo_params))
    w1, w2 = m.exo_states
    # a curve with the given jet: sigma(t) = s0 + s1 t + s2 t^2/2, w(t) the exosystem flow
    s0 = sp.symbols("s0_0:3", real=True)
    s1 = sp.symbols("s1_0:3", real=True)
    s2 = sp.symbols("s2_0:3", real=True)
    W1, W2 = sp.symbols("W1 W2", real=True)
    curve = {}
    for k, x in enumerate(red.sigma):
        curve[x] = s0[k] + s1[k] * t + s2[k] * t**2 / 2
        curve[jet_symbol(x, 1)] = s1[k] + s2[k] * t
        curve[jet_symbol(x, 2)] = s2[k]
    curve[w1] = W1 * sp.cos(Om * t) + W2 * sp.sin(Om * t)
    curve[w2] = -W1 * sp.sin(Om * t) + W2 * sp.cos(Om * t)
    params = {p: v for p, v in m.params.items()}
    pi_t = [sp.sympify(e).xreplace(curve) for e in red.pi]
    dpi = [sp.diff(e, t).subs(t, 0) for e in pi_t]
    at0 = lambda e: sp.sympify(e).xreplace(curve).subs(t, 0)  # noqa: E731
    args = list(s0) + list(s1) + list(s2) + [W1, W2, Om]
    sub = {x: e for x, e in zip(m.states, [at0(e) for e in red.pi])}
    sub.update({u: at0(e) for u, e in zip(m.inputs, red.c)})
    sub.update({jet_symbol(x, 1): d for x, d in zip(m.states, dpi)})
    sub.update({w1: W1, w2: W2})
    full = [sp.sympify(r).xreplace(sub).xreplace(params) for r in eqs.full_rows]
    F = [at0(r).xreplace(params) for r in red.rows]
    c = [at0(e).xreplace(params) for e in red.c]
    return {
        "eqs": eqs,
        "args": args,
        "full": sp.lambdify(args, full, "numpy"),
        "F": sp.lambdify(args, F, "numpy"),
        "c": sp.lambdify(args, c, "numpy"),
        "names": eqs.full_row_names,
        "params": {str(k): v for k, v in m.params.items()},
    }


def random_jet():
    # near hover, where both thrusts are positive (the model's T^(3/2) is real)
    s0 = np.array([RNG.uniform(0.02, 0.12), RNG.uniform(-0.1, 0.1), RNG.uniform(-0.02, 0.02)])
    return s0, RNG.uniform(-0.3, 0.3, 3), RNG.uniform(-0.5, 0.5, 3), RNG.uniform(-3, 3, 2), RNG.uniform(0.25, 1.5)


def call(fn, s0, s1, s2, w, om):
    return np.array(fn(*s0, *s1, *s2, *w, om), dtype=float)


def test_elimination_rows_vanish_identically_on_the_reconstruction(heli):
    used = [n for n in heli["names"] if n not in ("dot_wx", "dot_wy", "dot_wz")]
    for _ in range(20):
        jet = random_jet()
        rows = dict(zip(heli["names"], call(heli["full"], *jet)))
        assert max(abs(rows[n]) for n in used) < 1e-12


def test_zero_reduced_residual_zeroes_all_fifteen_rows_and_map_is_invertible(heli):
    for _ in range(10):
        s0, s1, s2, w, om = random_jet()

        def F(cb, s0=s0, s1=s1, s2=s2, w=w, om=om):
            return call(heli["F"], [s0[0], s0[1], cb], s1, s2, w, om)

        # choose the second derivatives from F1, F2 and c_b from F3 = 0
        cb = newton(lambda z: F(z)[2], 0.006, tol=1e-15, maxiter=50)
        r = F(cb)
        s2z = s2.copy()
        s2z[:2] = s2[:2] - r[:2]
        sig = np.array([s0[0], s0[1], cb])
        assert np.abs(call(heli["F"], sig, s1, s2z, w, om)).max() < 1e-11
        full = call(heli["full"], sig, s1, s2z, w, om)
        assert np.abs(full).max() < 1e-10
        # near that point the three remaining rows are M(.) times (F1, F2, F3) with M invertible
        h = 1e-6
        JF, Jfull = np.zeros((3, 3)), np.zeros((3, 3))
        for k in range(3):
            d2, dsig = s2z.copy(), sig.copy()
            if k < 2:
                d2[k] += h
            else:
                dsig[2] += h
            JF[:, k] = (call(heli["F"], dsig, s1, d2, w, om) - 0) / h
            Jfull[:, k] = (call(heli["full"], dsig, s1, d2, w, om)[-6:-3]) / h
        M = Jfull @ np.linalg.inv(JF)
        assert abs(np.linalg.det(M)) > 1e-3


def test_c_relations_equal_paper_eq_c(heli):
    m, g = heli["params"]["m"], heli["params"]["g"]
    for _ in range(20):
        s0, s1, s2, w, om = random_jet()
        TM, TT, ua, ub = call(heli["c"], s0, s1, s2, w, om)
        phi, th = s0[0], s0[1]
        k = m * (om**2 * w[0] + g)
        assert ub == s0[2]
        assert np.tan(ua) == pytest.approx(-np.tan(th) * np.cos(ub) / np.cos(phi), abs=1e-13)
        assert TM == pytest.approx(np.cos(phi) * np.cos(th) / (np.cos(ua) * np.cos(ub)) * k, rel=1e-13)
        assert TT == pytest.approx(TM * np.sin(ub) + np.sin(phi) * np.cos(th) * k, rel=1e-12)


def _pidot(p, s0, s1, TM, TT, ua, ub, printed: bool):
    """The paper's eq. (pidot), as printed or with the signs its own eq. (rot) implies."""
    phi = s0[0]
    dphi, dth = s1[0], s1[1]
    Jx, Jy, Jz = p["J_x"], p["J_y"], p["J_z"]
    QM = p["c_MQ"] * TM**1.5 + p["D_MQ"]
    QT = p["c_TQ"] * TT**1.5 + p["D_TQ"]
    ca = np.cos(ua) * np.cos(ub)
    tau = np.array(
        [
            p["c_bM"] * ub - QM * np.sin(ua) + TM * np.sin(ub) * p["h_M"] - TM * ca * p["y_M"] - TT * p["h_T"],
            p["c_aM"] * ua + QM * np.sin(ub) - QT + TM * np.sin(ua) * p["h_M"] - TM * ca * p["l_M"],
            -QM * ca - TM * np.sin(ub) * p["l_M"] + TT * p["l_T"],
        ]
    )
    c, s = np.cos(phi), np.sin(phi)
    sg = 1.0 if printed else -1.0  # printed: omega_z = +sin(phi) theta'; eq. (rot): -sin(phi) theta'
    gyro = np.array([(Jz - Jy) * sg * c * s * dth**2, (Jx - Jz) * sg * s * dphi * dth, (Jy - Jx) * c * dphi * dth])
    rhs = (tau - gyro) / np.array([Jx, Jy, Jz])
    M = np.array([[1, 0, 0], [0, c, sg * s], [0, -s, sg * c]])
    return M @ rhs


def test_derived_rows_match_pidot_with_signs_of_eq_rot_not_as_printed(heli):
    p = heli["params"]
    worst_printed = 0.0
    for _ in range(20):
        s0, s1, s2, w, om = random_jet()
        r = call(heli["F"], s0, s1, s2, w, om)
        TM, TT, ua, ub = call(heli["c"], s0, s1, s2, w, om)
        corr = _pidot(p, s0, s1, TM, TT, ua, ub, printed=False)
        # F1 is eq. (pidot)'s first row everywhere; F3 = -(theta' phi' - third row)/cos(phi)
        assert s2[0] - r[0] == pytest.approx(corr[0], rel=1e-11, abs=1e-11)
        assert r[2] == pytest.approx(-(s1[0] * s1[1] - corr[2]) / np.cos(s0[0]), rel=1e-10, abs=1e-11)
        # where F3 = 0 (c_b chosen so), F2 is eq. (pidot)'s second row
        cb = newton(
            lambda z, s0=s0, s1=s1, s2=s2, w=w, om=om: call(heli["F"], [s0[0], s0[1], z], s1, s2, w, om)[2],
            0.006,
            tol=1e-15,
        )
        sig = np.array([s0[0], s0[1], cb])
        r = call(heli["F"], sig, s1, s2, w, om)
        TM, TT, ua, ub = call(heli["c"], sig, s1, s2, w, om)
        corr = _pidot(p, sig, s1, TM, TT, ua, ub, printed=False)
        assert s2[1] - r[1] == pytest.approx(corr[1], rel=1e-10, abs=1e-10)
        assert s1[0] * s1[1] == pytest.approx(corr[2], rel=1e-9, abs=1e-10)
        printed = _pidot(p, sig, s1, TM, TT, ua, ub, printed=True)
        worst_printed = max(worst_printed, abs(s2[1] - r[1] - printed[1]), abs(s1[0] * s1[1] - printed[2]))
    assert worst_printed > 1e-2  # the printed signs give different equations away from hover
