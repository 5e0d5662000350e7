"""Exact steady states of the shipped models, computed without regsym.

    reference(model_name, w [N, 2], mu [N, 1]) -> {state_or_input_name: [N] float64 array}

covers ``pendulum`` (closed form), ``linear_mimo`` (Francis' equations by linear
algebra), ``nmp_scalar`` and ``poly_cascade`` (exact harmonic balance in complex
monomials, see below) and ``underactuated`` (closed form of its minimum-norm member,
NaN on orbits beyond its existence limit; :func:`underactuated_family` gives every member
and :func:`underactuated_limit` the limit). Every point has its own (w, Omega); at w = 0 the result is
the trim. Nothing here imports regsym: the only thing read from ``models/`` is the
parameter values (and linear_mimo's matrices), by importing the model file itself.

Exact harmonic balance. With zeta = w1 - i w2 the harmonic exosystem gives
L_s zeta = i Omega zeta and L_s conj(zeta) = -i Omega conj(zeta), so the monomial
zeta^j conj(zeta)^l is an eigenfunction of L_s with eigenvalue i (j - l) Omega.
A polynomial in w is a finite sum of such monomials (:class:`ZPoly`), and the
bounded solution p of the linear ODE  L_s p = a p + g  for a polynomial g and a
hyperbolic rate (a != 0) is, coefficient by coefficient,
p_jl = g_jl / (i (j - l) Omega - a): unique, polynomial, no iteration.
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

import numpy as np

MODELS = Path(__file__).resolve().parent.parent / "models"


@functools.cache
def model_module(name: str):
    """The model file itself, imported as a plain module (sympy only)."""
    spec = importlib.util.spec_from_file_location(f"_ref_{name}", MODELS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def model_params(name: str) -> dict:
    """{parameter name: float value} from the model file."""
    return {str(k): float(v) for k, v in model_module(name).params.items()}


# --- polynomials in zeta, conj(zeta) with per-point coefficients ------------------------


class ZPoly:
    """sum_{j,l} c_jl zeta^j conj(zeta)^l, each c_jl a complex array [N] (one per point)."""

    def __init__(self, coeffs: dict):
        self.c = {k: np.asarray(v, dtype=complex) for k, v in coeffs.items()}

    @classmethod
    def const(cls, value):
        return cls({(0, 0): value})

    def __add__(self, other):
        other = other if isinstance(other, ZPoly) else ZPoly.const(other)
        out = dict(self.c)
        for k, v in other.c.items():
            out[k] = out.get(k, 0) + v
        return ZPoly(out)

    __radd__ = __add__

    def __neg__(self):
        return ZPoly({k: -v for k, v in self.c.items()})

    def __sub__(self, other):
        return self + (-other)

    def __mul__(self, other):
        if not isinstance(other, ZPoly):
            return ZPoly({k: v * other for k, v in self.c.items()})
        out = {}
        for (j1, l1), a in self.c.items():
            for (j2, l2), b in other.c.items():
                k = (j1 + j2, l1 + l2)
                out[k] = out.get(k, 0) + a * b
        return ZPoly(out)

    __rmul__ = __mul__

    def __pow__(self, n: int):
        out = ZPoly.const(1.0)
        for _ in range(n):
            out = out * self
        return out

    def lie(self, omega):
        """L_s along w' = (Omega w2, -Omega w1)."""
        return ZPoly({(j, l): 1j * (j - l) * omega * v for (j, l), v in self.c.items()})

    def bounded_solution(self, a, omega):
        """p with L_s p = a p + self (a real, nonzero: the unique bounded solution)."""
        if np.any(np.asarray(a) == 0):
            raise ValueError("rate a = 0: the steady state is not unique")
        return ZPoly({(j, l): v / (1j * (j - l) * omega - a) for (j, l), v in self.c.items()})

    def __call__(self, w):
        zeta = w[:, 0] - 1j * w[:, 1]
        val = sum(v * zeta**j * np.conj(zeta) ** l for (j, l), v in self.c.items())
        val = np.broadcast_to(val, (len(w),))
        scale = 1.0 + np.abs(val)
        assert np.all(np.abs(np.imag(val)) <= 1e-12 * scale), "a real polynomial evaluated complex"
        return np.array(np.real(val), dtype=float)


def exo_polys(n: int):
    """w1 and w2 as ZPolys (n points)."""
    half = np.full(n, 0.5)
    return ZPoly({(1, 0): half, (0, 1): half}), ZPoly({(1, 0): 0.5j * np.ones(n), (0, 1): -0.5j * np.ones(n)})


# --- the models ----------------------------------------------------------------------


def pendulum(w, mu):
    p = model_params("pendulum")
    w1, w2, om = w[:, 0], w[:, 1], mu[:, 0]
    ml2 = p["M"] * p["l"] ** 2
    u = ml2 * (-(om**2) * w1 + p["g"] / p["l"] * np.sin(w1)) + p["b"] * om * w2
    return {"theta": w1.copy(), "omega": om * w2, "u_tau": u}


def francis(A, B, P, C, Q, S):
    """Solve Pi S = A Pi + B Gamma + P, 0 = C Pi + Q by Kronecker products."""
    n, m = B.shape
    s = S.shape[0]
    p = C.shape[0]
    I_s = np.eye(s)
    top = np.hstack([np.kron(I_s, A) - np.kron(S.T, np.eye(n)), np.kron(I_s, B)])
    bot = np.hstack([np.kron(I_s, C), np.zeros((p * s, m * s))])
    rhs = -np.concatenate([P.flatten(order="F"), Q.flatten(order="F")])
    z = np.linalg.solve(np.vstack([top, bot]), rhs)
    Pi = z[: n * s].reshape((n, s), order="F")
    Gam = z[n * s :].reshape((m, s), order="F")
    return Pi, Gam


def linear_mimo_matrices():
    """A, B, P, C, Q of models/linear_mimo.py as float arrays."""
    lm = model_module("linear_mimo")
    return tuple(np.array(getattr(lm, k).xreplace(lm.params), dtype=float) for k in "ABPCQ")


def linear_mimo(w, mu):
    A, B, P, C, Q = linear_mimo_matrices()
    n, m = B.shape
    out = np.empty((len(w), n + m))
    for om in np.unique(mu[:, 0]):
        rows = mu[:, 0] == om
        Pi, Gam = francis(A, B, P, C, Q, np.array([[0.0, om], [-om, 0.0]]))
        out[rows] = w[rows] @ np.vstack([Pi, Gam]).T
    names = ["x1", "x2", "x3", "x4", "u1", "u2"]
    return {k: out[:, i] for i, k in enumerate(names)}


def nmp_scalar(w, mu):
    p = model_params("nmp_scalar")
    om = mu[:, 0]
    W1, W2 = exo_polys(len(w))
    X1, X2 = W1, W2 * om  # the output forces x1 = w1, so x2 = L_s w1 = Omega w2
    g = p["q_0"] + p["q_1"] * X1 + p["q_2"] * X1 * X2 + p["q_3"] * X1**3
    Z = g.bounded_solution(p["a_z"], om)  # z' = a_z z + g, a_z > 0: the unique bounded solution
    x1, x2, z = X1(w), X2(w), Z(w)
    dx2 = X2.lie(om)(w)
    u = dx2 + p["k_g"] * np.sin(x1) + p["b_d"] * x2 - (p["g_1"] * x1 + p["g_0"]) * z
    return {"x1": x1, "x2": x2, "z": z, "u_f": u}


def poly_cascade(w, mu):
    p = model_params("poly_cascade")
    om = mu[:, 0]
    W1, W2 = exo_polys(len(w))
    X1 = W1
    X2 = X1.lie(om)
    X3 = p["q_0"] + p["q_1"] * W2 + p["q_2"] * W1**2
    X4 = X3.lie(om)
    Z1 = (X1**2 + X3).bounded_solution(-p["lam_1"], om)
    Z2 = (Z1**2 + X1 * Z1 + X4).bounded_solution(-p["lam_2"], om)
    x1, x2, x3, x4, z1, z2 = (P(w) for P in (X1, X2, X3, X4, Z1, Z2))
    dx2, dx4 = X2.lie(om)(w), X4.lie(om)(w)
    # B(x) [u1, u2] = rhs, B = [[2 + x1^2, x3], [-x3, 1]]: Cramer's rule
    r1 = dx2 + x1 + p["beta"] * x1**3 - x1 * z1
    r2 = dx4 + x3 + p["delta"] * x4 - x1 * x3 - p["gam"] * z2
    det = 2 + x1**2 + x3**2
    u1 = (r1 - x3 * r2) / det
    u2 = ((2 + x1**2) * r2 + x3 * r1) / det
    return {"x1": x1, "x2": x2, "x3": x3, "x4": x4, "z1": z1, "z2": z2, "u1": u1, "u2": u2}


def underactuated_limit(mu):
    """Largest orbit radius with a steady state: a_t / Omega^2 (sin(phi) = -Omega^2 w1 / a_t)."""
    p = model_params("underactuated")
    return p["a_t"] / np.asarray(mu, dtype=float)[..., 0] ** 2


def underactuated_family(w, mu, C=lambda r2: 0.0 * r2):
    """The member pi_psi = G(w1) + C(|w|^2) of the underactuated plant's family (C = 0: the
    minimum-norm member). NaN wherever the orbit through w exceeds the existence limit."""
    p = model_params("underactuated")
    om = mu[:, 0]
    w1, w2 = w[:, 0], w[:, 1]
    k = om**2 / p["a_t"]
    r2 = w1**2 + w2**2
    exists = np.sqrt(r2) < underactuated_limit(mu)
    kw = np.where(exists, k * w1, np.nan)
    root = np.sqrt(1.0 - kw**2)  # cos(pi_phi) > 0 on the branch through 0
    G = (w1 * root + np.arcsin(kw) / k) / (2.0 * p["rho_w"])
    return {
        "x1": np.where(exists, w1, np.nan),
        "x2": np.where(exists, om * w2, np.nan),
        "phi": -np.arcsin(kw),
        "psi": G + C(r2),
        "u_phi": -k * om * w2 / root,
    }


def underactuated(w, mu):
    return underactuated_family(w, mu)


def maglev(w, mu):
    """Closed form: x_m = 1 + w1, v_m = Omega w2, i_c = (1 + w1) sqrt(g + Omega^2 w1) (models/maglev.py)."""
    p = model_params("maglev")
    w1, w2, om = w[:, 0], w[:, 1], mu[:, 0]
    return {"x_m": 1 + w1, "v_m": om * w2, "i_c": (1 + w1) * np.sqrt((p["g"] + om**2 * w1) / p["k_m"])}


# --- Taylor coefficients, degree by degree, in the basis w1^(d - j) w2^j, j = 0..d ---------------


def _homogeneous(expr, d: int, w1, w2) -> np.ndarray:
    """[d + 1]: the coefficients of w1^(d - j) w2^j in the polynomial ``expr`` (sympy)."""
    import sympy as sp

    poly = sp.Poly(sp.expand(expr), w1, w2)
    return np.array([float(poly.coeff_monomial(w1 ** (d - j) * w2**j)) for j in range(d + 1)])


def maglev_series(omega: float, top: int) -> dict:
    """{(name, d): [d + 1]} for d <= top: the closed form's Taylor coefficients (sympy's series of
    sqrt in w1; i_c depends on w1 alone)."""
    import sympy as sp

    p = model_params("maglev")
    w1, w2 = sp.symbols("w1 w2")
    t = sp.Symbol("t")
    i_c = sp.expand(sp.series((1 + t * w1) * sp.sqrt((p["g"] + omega**2 * t * w1) / p["k_m"]), t, 0, top + 1).removeO())
    out = {}
    for d in range(top + 1):
        out["i_c", d] = _homogeneous(i_c.coeff(t, d), d, w1, w2)
        out["x_m", d] = _homogeneous(sp.Integer(1) if d == 0 else (w1 if d == 1 else sp.Integer(0)), d, w1, w2)
        out["v_m", d] = _homogeneous(omega * w2 if d == 1 else sp.Integer(0), d, w1, w2)
    return out


def ball_beam_series(omega: float, top: int) -> dict:
    """{(name, d): [d + 1]} for d <= top: the ball and beam's steady state as a power series, by its
    own recursion (models/ball_beam.py's docstring). With r_b = w1 the ball's equation is
    B g th = Omega^2 w1 + B w1 (L_s th)^2 + B g (th - sin th), whose degree-d part on the right
    involves th's degrees below d only: th_1 = Omega^2 w1 / (B g), then each degree in turn.
    The torque follows from the beam's equation, truncated degree by degree."""
    import sympy as sp

    p = model_params("ball_beam")
    M, J, Jb, g = p["M"], p["J"], p["J_b"], p["g"]
    B = M / (Jb / p["R_b"] ** 2 + M)
    w1, w2, t = sp.symbols("w1 w2 t")

    def lie(q):
        return sp.expand(omega * w2 * sp.diff(q, w1) - omega * w1 * sp.diff(q, w2))

    def trunc(q, d):  # the part of q of degree <= d (q a polynomial in w1, w2)
        q = sp.expand(q.subs({w1: t * w1, w2: t * w2}, simultaneous=True))
        return sp.expand(sum(q.coeff(t, k) for k in range(d + 1)))

    def sin_(x, d):
        return trunc(sum((-1) ** k * x ** (2 * k + 1) / sp.factorial(2 * k + 1) for k in range(d // 2 + 1)), d)

    def cos_(x, d):
        return trunc(sum((-1) ** k * x ** (2 * k) / sp.factorial(2 * k) for k in range(d // 2 + 1)), d)

    th = sp.Integer(0)
    for d in range(1, top + 1):
        rhs = omega**2 * w1 + B * w1 * lie(th) ** 2 + B * g * (th - sin_(th, d))
        part = sp.expand(trunc(rhs, d) - trunc(rhs, d - 1))
        th = th + part / (B * g)
    thd = lie(th)
    tau = trunc((M * w1**2 + J + Jb) * lie(thd) + 2 * M * w1 * omega * w2 * thd + M * g * w1 * cos_(th, top), top)
    series = {"r_b": w1, "rd_b": omega * w2, "th": th, "thd": thd, "tau": tau}
    out = {}
    for name, q in series.items():
        q = sp.expand(sp.sympify(q).subs({w1: t * w1, w2: t * w2}, simultaneous=True))
        for d in range(top + 1):
            out[name, d] = _homogeneous(q.coeff(t, d), d, w1, w2)
    return out


REFERENCES = {
    "maglev": maglev,
    "pendulum": pendulum,
    "linear_mimo": linear_mimo,
    "nmp_scalar": nmp_scalar,
    "poly_cascade": poly_cascade,
    "underactuated": underactuated,
}


def reference(model_name: str, w, mu) -> dict:
    """Exact steady state of ``model_name`` at points w [N, 2], mu [N, 1] (Omega):
    {state_or_input_name: [N] float64 array}. KeyError for a model without a reference."""
    if model_name not in REFERENCES:
        raise KeyError(f"no exact reference for {model_name!r} (have {', '.join(REFERENCES)})")
    w = np.atleast_2d(np.asarray(w, dtype=float))
    mu = np.atleast_2d(np.asarray(mu, dtype=float))
    if w.shape[1] != 2 or mu.shape != (len(w), 1):
        raise ValueError(f"need w [N, 2] and mu [N, 1], got {w.shape} and {mu.shape}")
    return REFERENCES[model_name](w, mu)
