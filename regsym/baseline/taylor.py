"""Taylor series of the steady state about w = 0, order by order (Huang, Krener).

sigma(w) = sum_d sigma_d(w) with sigma_d homogeneous of degree d in w. For a
linear exosystem L_s maps degree-d polynomials to degree-d polynomials (matrix
``lie_matrix``), so the degree-d part of the residual is

    A0 sigma_d + A1 L sigma_d + A2 L^2 sigma_d + q_d = 0,

with A_i the residual's Jacobian in the i-th jet at the trim and q_d the
degree-d part of the residual of the lower-order truncation. Degree 1 is the
Francis/Sylvester equation; every degree is a linear solve with the same
structure. q_d is the d-th Taylor coefficient along rays w = t u, computed by
the Cauchy integral over a circle of complex t (the generated residual is
analytic and runs in complex arithmetic): exact for the polynomial part, with
round-off ~1e-16 / rho^d, where nested forward-mode AD would cost 2^d passes. The smallest singular value of each
degree's operator is reported: it vanishes at a resonance k omega = an
eigenfrequency of the zero dynamics.
"""
from __future__ import annotations

import time

import numpy as np
import torch

from ..errors import InputError
from ..generated import Generated
from ..solution import Solution, register, residual
from ..steady import mu_vector, trim
from .common import DiscValidity, check_radius, check_square, harmonic_frequency

MAX_ORDER = 40   # the highest --order accepted


def lie_matrix(d: int, omega: float) -> np.ndarray:
    """L_s on homogeneous degree-d polynomials in the basis w1^(d-j) w2^j, j = 0..d."""
    L = np.zeros((d + 1, d + 1))
    for j in range(d + 1):
        a, b = d - j, j
        if a > 0:
            L[j + 1, j] += omega * a      # a w1^(a-1) w2^b * (omega w2)
        if b > 0:
            L[j - 1, j] -= omega * b      # b w1^a w2^(b-1) * (-omega w1)
    return L


def monomials(w: torch.Tensor, d: int) -> torch.Tensor:
    """[..., d+1]: w1^(d-j) w2^j."""
    w1, w2 = w[..., 0], w[..., 1]
    return torch.stack([w1 ** (d - j) * w2 ** j for j in range(d + 1)], dim=-1)


def evaluate(coefs: list, w: torch.Tensor) -> torch.Tensor:
    """sum over degrees of coefs[d] [K, d+1] applied to the monomials of w: [..., K]."""
    out = 0.0
    for d, c in enumerate(coefs):
        out = out + monomials(w, d) @ torch.as_tensor(c, dtype=w.dtype).T
    return out


@register("taylor")
class TaylorSolution(DiscValidity, Solution):
    required_arrays = ("order", "omega", "mu", "radius")

    def _coefs(self, which: str):
        n = int(self.arrays["order"])
        return [self.arrays[f"{which}_{d}"] for d in range(n + 1)]

    def jet(self, w, mu):
        W = torch.as_tensor(w, dtype=torch.float64)
        return tuple(evaluate(self._coefs(k), W).numpy() for k in ("sig", "d1", "d2"))


def _homogeneous_part(g, d: int, n_dirs: int, *, rho: float = 1.0, n_fft: int = 48) -> np.ndarray:
    """d-th Taylor coefficient in t of g(t) [n_dirs, rows] at t = 0, by the Cauchy integral on |t| = rho
    (trapezoidal rule in complex arithmetic: exact for polynomials of degree < n_fft, well conditioned)."""
    phase = np.exp(2j * np.pi * np.arange(n_fft) / n_fft)
    t = torch.as_tensor(np.repeat(rho * phase[:, None], n_dirs, axis=1).ravel(), dtype=torch.complex128)
    vals = g(t).reshape(n_fft, n_dirs, -1).numpy()
    coef = np.tensordot(phase ** (-d), vals, axes=(0, 0)) / n_fft / rho ** d
    return coef.real


def solve_taylor(gen: Generated, *, order: int, mu: dict | None = None, formulation: str | None = None,
                 radius: float | None = None, report_radii=(0.5, 1, 2, 3, 4, 5, 6)) -> TaylorSolution:
    """Power series of sigma about w = 0 up to ``order`` at the given exosystem parameters."""
    t0 = time.perf_counter()
    if not isinstance(order, int) or isinstance(order, bool) or order < 1:
        raise InputError("--order", "order", f"must be a positive integer, got {order!r}")
    if order > MAX_ORDER:
        raise InputError("--order", "order", f"{order} is above the limit {MAX_ORDER} (the cost grows steeply "
                                             "with the order: 30 takes about 20 s for the pendulum)")
    form = check_square(gen, formulation)
    name = form["name"]
    K = len(form["sigma"])
    mu_v = mu_vector(gen, mu)
    omega = harmonic_frequency(gen, mu_v)
    radius = check_radius(radius if radius is not None else (gen.meta.get("exo_radius") or 1.0))
    res_fn = gen.residual_fn(name)
    mu_t = torch.as_tensor(mu_v, dtype=torch.float64)
    t = trim(gen, mu_v, name)
    sig0 = torch.tensor([t[n] for n in form["sigma"]], dtype=torch.float64)
    z = torch.zeros(K, dtype=torch.float64)
    w0 = torch.zeros(2, dtype=torch.float64)
    def at_trim(i, v):
        jet = [sig0, z, z]
        jet[i] = jet[i] + v
        return res_fn(*jet, w0, mu_t)

    A = [torch.func.jacrev(lambda v, i=i: at_trim(i, v))(z).numpy() for i in range(3)]
    sig = [sig0.numpy()[:, None]]
    d1 = [np.zeros((K, 1))]
    d2 = [np.zeros((K, 1))]
    smin = []
    for d in range(1, order + 1):
        ndir = 2 * (d + 1)
        ang = np.pi * np.arange(ndir) / ndir
        U = torch.tensor(np.column_stack([np.cos(ang), np.sin(ang)]))
        Uc = U.to(torch.complex128)

        def g(tt, Uc=Uc):
            w = tt[:, None] * Uc.repeat(len(tt) // len(Uc), 1)
            mus = mu_t.to(torch.complex128).expand(len(tt), -1)
            return res_fn(evaluate(sig, w), evaluate(d1, w), evaluate(d2, w), w, mus)

        q_dir = _homogeneous_part(g, d, ndir)
        V = monomials(U, d).numpy()                              # [ndir, d+1]
        q = np.linalg.lstsq(V, q_dir, rcond=None)[0].T             # [rows, d+1]
        L = lie_matrix(d, omega)
        I = np.eye(d + 1)
        op = np.kron(A[0], I) + np.kron(A[1], L) + np.kron(A[2], L @ L)
        smin.append(float(np.linalg.svd(op, compute_uv=False).min()))
        c = np.linalg.solve(op, -q.ravel()).reshape(K, d + 1)
        sig.append(c)
        d1.append(c @ L.T)
        d2.append(c @ (L @ L).T)
    arrays = {"order": np.array(order), "omega": np.array(omega), "mu": mu_v, "radius": np.array(radius)}
    for d in range(order + 1):
        arrays[f"sig_{d}"], arrays[f"d1_{d}"], arrays[f"d2_{d}"] = sig[d], d1[d], d2[d]
    sol = TaylorSolution(gen=gen, formulation=name, arrays=arrays,
                         config={"method": "taylor", "order": order, "radius": radius,
                                 "mu": dict(zip(gen.meta["exo_params"], mu_v.tolist()))})
    sol.metrics = {"smallest_singular_value_by_degree": smin,
                   "residual_on_circles": _truncation_table(sol, order, report_radii, mu_v)}
    sol.stats = {"seconds": time.perf_counter() - t0}
    return sol


def _truncation_table(sol: TaylorSolution, order: int, radii, mu_v) -> dict:
    """max |residual| on circles of radius r for every truncation order n <= order."""
    theta = np.linspace(0, 2 * np.pi, 73)[:-1]
    table = {}
    for n in range(1, order + 1):
        part = TaylorSolution(gen=sol.gen, formulation=sol.formulation, arrays=dict(sol.arrays, order=np.array(n)))
        row = {}
        for r in radii:
            w = np.column_stack([r * np.cos(theta), -r * np.sin(theta)])
            with np.errstate(all="ignore"):
                val = np.max(np.abs(residual(part, w, np.repeat(mu_v[None], len(theta), 0))))
            row[str(r)] = float(val) if np.isfinite(val) else None
        table[str(n)] = row
    return table
