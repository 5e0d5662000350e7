"""Online estimate of an exosystem of several tones (and a bias) from one measured signal.

Numerics only (batched torch float64; no I/O). The exosystem is T tones, tone k the pair of
states (i_k, j_k) with ``w_i' = Om_k w_j, w_j' = -Om_k w_i``, and at most one constant bias; the
controller measures ``y = c . w`` (by default the sum of each tone's first state and the bias:
the deck height of models/helicopter_sea.py). Then ``y`` obeys ``P(s) y = 0`` with
``P(s) = s^beta prod_k (s^2 + theta_k)``, ``theta_k = Om_k^2``, beta = 1 with a bias, of order
``n = 2 T + beta``. Writing ``prod_k (s^2 + theta_k) = sum_m a_m s^(2 (T - m))`` (a_0 = 1, a_m the
m-th elementary symmetric polynomial of the thetas), ``y^(n) = -sum_m a_m y^(n - 2 m)``: a
regression linear in ``a = (a_1 .. a_T)``.

The estimator state is ``eta = (xi_0 .. xi_n, a_hat_1 .. a_hat_T, w_hat_1 .. w_hat_nw)`` per row:

* **Filter** (bandwidth ``lam``): ``xi_k = s^k F y`` with ``F(s) = lam^(n+1) / (s + lam)^(n+1)``,
  a chain of integrators (the one-tone estimator's, of higher order). Up to a transient that
  decays like ``t^n exp(-lam t)``, ``xi_n = -phi . a`` with ``phi_m = xi_(n - 2 m)``; no derivative
  of the noisy y is taken.
* **Coefficients** (normalised gradient, gain ``gamma``): ``a_hat' = -gamma phi (xi_n + phi . a_hat)
  / m^2``, ``m^2 = rho + |phi|^2``; the error obeys ``a_tilde' = -gamma (phi phi^T / m^2) a_tilde``,
  which converges wherever phi is persistently exciting (every tone of nonzero amplitude and
  distinct frequencies). The thetas are the roots of ``sum_m a_m x^(T - m)`` (the eigenvalues of
  its companion matrix, sorted; a complex pair, as in a transient, counts by its real part), each
  clamped to its tone's range; tone k gets the k-th smallest (the tones' ranges must not overlap:
  :func:`tone_order`).
* **State** (observer with the estimated frequencies, bandwidth ``lam_obs``):
  ``w_hat' = S(Om_hat) w_hat + L (y - c . w_hat)``, L by Ackermann's formula so that the error's
  poles are all at ``-lam_obs`` when Om_hat is the truth.

Initial state from the guess (Om0, y(0)): ``w_hat(0)`` puts y(0) on the first tone's first state;
the filter starts at the steady state of the signal that guess describes, a_hat(0) from Om0.
docs/estimator.md gives the conditions and the measured convergence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..errors import InputError


@dataclass(frozen=True)
class ToneGains:
    filter_bandwidth: float = 1.0  # lam (rad/s)
    gain: float = 5.0  # gamma (1/s): from the corners of helicopter_sea's ranges, within 1e-4 in 30-40 s
    observer_bandwidth: float = 1.0  # lam_obs (rad/s)
    rho: float = 1e-8  # normalisation floor: below it the estimate barely moves


def tone_order(lo, hi, names) -> np.ndarray:
    """The tones' indices by increasing frequency range; InputError naming the tones whose ranges
    [lo_k, hi_k] overlap (the estimate's sorted roots could not be told apart)."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    order = np.argsort(lo)
    for a, b in zip(order[:-1], order[1:]):
        if hi[a] >= lo[b]:
            raise InputError(
                "exo_params",
                f"{names[a]}, {names[b]}",
                f"the tones' frequency ranges [{lo[a]:g}, {hi[a]:g}] and [{lo[b]:g}, {hi[b]:g}] overlap: "
                "an estimate of the frequencies from one signal cannot tell these tones apart",
            )
    return order


class ToneEstimator:
    """The estimator above, batched over rows. ``tones``: the index pairs of each tone's states;
    ``bias``: the index of the bias state or None; ``nw``: the exosystem's states; ``c`` [nw]:
    the measured combination; ``lo``, ``hi`` [T]: each tone's frequency range (the projection);
    ``params``: the index of each tone's frequency among the exosystem parameters (default 0 .. T-1)."""

    def __init__(self, tones, bias, nw: int, c, lo, hi, gains: ToneGains | None = None, names=None, params=None):
        self.g = gains or ToneGains()
        for key in ("filter_bandwidth", "gain", "observer_bandwidth", "rho"):
            v = getattr(self.g, key)
            if not (math.isfinite(v) and v > 0):
                raise InputError("estimator", key, f"must be a finite positive number, got {v!r}")
        self.tones = [tuple(t) for t in tones]
        self.bias = bias
        self.T = len(self.tones)
        self.params = list(range(self.T)) if params is None else [int(p) for p in params]
        self.nw = nw
        self.n = 2 * self.T + (bias is not None)
        if self.n != nw:
            raise InputError("exosystem", "biases", "the estimator takes at most one bias (one signal sees their sum)")
        self.c = torch.as_tensor(np.asarray(c, dtype=float))
        self.lo = torch.as_tensor(np.asarray(lo, dtype=float))
        self.hi = torch.as_tensor(np.asarray(hi, dtype=float))
        self.order = torch.as_tensor(tone_order(lo, hi, names or [f"tone {k + 1}" for k in range(self.T)]))
        lam, n = self.g.filter_bandwidth, self.n
        self.f_coef = torch.tensor(  # (s + lam)^(n+1)'s coefficients of s^0 .. s^n
            [math.comb(n + 1, i) * lam ** (n + 1 - i) for i in range(n + 1)], dtype=torch.float64
        )
        lam_o = self.g.observer_bandwidth
        self.q_coef = [math.comb(n, i) * lam_o ** (n - i) for i in range(n + 1)]  # (s + lam_obs)^n, s^i

    # --- layout of eta ---------------------------------------------------------------------
    def _parts(self, eta):
        n, T = self.n, self.T
        return eta[:, : n + 1], eta[:, n + 1 : n + 1 + T], eta[:, n + 1 + T :]

    def measure(self, w: torch.Tensor) -> torch.Tensor:
        """y [B] = c . w."""
        return w @ self.c

    def S(self, om: torch.Tensor) -> torch.Tensor:
        """[B, nw, nw] the exosystem's matrix at the frequencies om [B, T]."""
        A = torch.zeros(om.shape[0], self.nw, self.nw, dtype=torch.float64)
        for k, (i, j) in enumerate(self.tones):
            A[:, i, j], A[:, j, i] = om[:, k], -om[:, k]
        return A

    def omegas(self, eta: torch.Tensor, clamp: bool = True) -> torch.Tensor:
        """[B, T] the frequencies the coefficients give, each clamped to its tone's range (or not)."""
        _, a, _ = self._parts(eta)
        T = self.T
        comp = torch.zeros(a.shape[0], T, T, dtype=torch.float64)
        comp[:, 0, :] = -a  # x^T + a_1 x^(T-1) + ... + a_T: roots are -theta
        if T > 1:
            comp[:, 1:, :-1] = torch.eye(T - 1, dtype=torch.float64)
        roots = torch.linalg.eigvals(comp).real if T > 1 else -a
        theta = torch.sort(-roots, dim=1).values.clamp(min=0.0)
        om = torch.empty_like(theta)
        om[:, self.order] = theta.sqrt()
        return torch.maximum(torch.minimum(om, self.hi), self.lo) if clamp else om

    def w_hat(self, eta: torch.Tensor) -> torch.Tensor:
        """[B, nw] the estimated exosystem state."""
        return self._parts(eta)[2]

    def _coefficients(self, om: torch.Tensor) -> torch.Tensor:
        """[B, T] a_1 .. a_T of prod_k (x + Om_k^2)."""
        a = torch.ones(om.shape[0], 1, dtype=torch.float64)
        for k in range(self.T):
            th = (om[:, k] ** 2)[:, None]
            a = torch.cat([a, torch.zeros_like(th)], 1) + torch.cat([torch.zeros_like(th), th * a], 1)
        return a[:, 1:]

    def initial_guess(self, y0, omega0) -> torch.Tensor:
        """eta(0) from y(0) [B] and the guess omega0 [B, T] (clamped to the ranges)."""
        y0 = torch.as_tensor(y0, dtype=torch.float64).reshape(-1)
        B = len(y0)
        om = torch.as_tensor(omega0, dtype=torch.float64).reshape(B, self.T)
        om = torch.maximum(torch.minimum(om, self.hi), self.lo)
        w = torch.zeros(B, self.nw, dtype=torch.float64)
        i0 = self.tones[0][0]
        w[:, i0] = y0 / self.c[i0]
        lam, n = self.g.filter_bandwidth, self.n
        xi = torch.zeros(B, n + 1, dtype=torch.float64)
        for k, (i, j) in enumerate(self.tones):  # the filter's steady state on the guessed signal
            jw = 1j * om[:, k].to(torch.complex128)
            F = lam ** (n + 1) / (jw + lam) ** (n + 1)
            A = (self.c[i] + 1j * self.c[j]) * (w[:, i] - 1j * w[:, j]).to(torch.complex128)
            xi += torch.stack([torch.real(jw**p * F * A) for p in range(n + 1)], 1)
        return torch.cat([xi, self._coefficients(om), w], 1)

    def _gain(self, om: torch.Tensor) -> torch.Tensor:
        """[B, nw] the observer's L at the frequencies om [B, T] (Ackermann)."""
        A = self.S(om)
        B, n = A.shape[0], self.nw
        rows = [self.c.expand(B, n)]
        for _ in range(n - 1):
            rows.append(torch.einsum("bi,bij->bj", rows[-1], A))
        O = torch.stack(rows, 1)  # [B, n, n]
        e_n = torch.zeros(B, n, 1, dtype=torch.float64)
        e_n[:, -1] = 1.0
        v = torch.linalg.solve(O, e_n)
        q = torch.zeros_like(A)
        for coef in reversed(self.q_coef):  # Horner: q(A)
            q = q @ A + coef * torch.eye(n, dtype=torch.float64)
        return (q @ v)[:, :, 0]

    def rhs(self, eta: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """eta' [B, len(eta)] given the measurement y [B]."""
        g, n, T = self.g, self.n, self.T
        xi, a, w = self._parts(eta)
        dxi_last = self.f_coef[0] * y - (xi * self.f_coef[None]).sum(1)
        dxi = torch.cat([xi[:, 1:], dxi_last[:, None]], 1)
        phi = torch.stack([xi[:, n - 2 * m] for m in range(1, T + 1)], 1)
        err = xi[:, n] + (phi * a).sum(1)
        da = -g.gain * phi * (err / (g.rho + (phi**2).sum(1)))[:, None]
        om = self.omegas(eta)
        innov = y - self.measure(w)
        dw = torch.einsum("bij,bj->bi", self.S(om), w) + self._gain(om) * innov[:, None]
        return torch.cat([dxi, da, dw], 1)
