"""Online estimate of the exosystem (w1, w2, Omega) from the measured w1(t) alone.

Numerics only (batched torch float64; no I/O). The exosystem is the harmonic oscillator of
models/helicopter.py, ``w1' = Omega w2, w2' = -Omega w1``, so ``w1 = r cos(Omega t + phi)``,
``w2 = -r sin(Omega t + phi)`` and ``y = w1`` obeys ``y'' = -theta y`` with ``theta = Omega^2``.

The estimator state is ``eta = (z1, z2, z3, theta_hat, w1_hat, w2_hat)`` per row:

* **Filter** (bandwidth ``lam``): ``z = (F y, s F y, s^2 F y)`` with ``F(s) = lam^3 / (s + lam)^3``:
  ``z1' = z2, z2' = z3, z3' = lam^3 (y - z1) - 3 lam^2 z2 - 3 lam z3``. Since F is linear and
  time-invariant, ``z3 = -theta z1`` up to terms that decay like ``t^2 exp(-lam t)``: a regression
  linear in the unknown theta, with every signal filtered (no derivative of the noisy y).
* **Frequency** (normalised gradient, gain ``gamma``):
  ``theta_hat' = -gamma z1 (z3 + theta_hat z1) / m^2``, ``m^2 = rho + z1^2 + z2^2 / Omega_hat^2``,
  projected onto ``[omega_min^2, omega_max^2]``. With ``theta_tilde = theta_hat - theta`` this is
  ``theta_tilde' = -gamma (z1^2 / m^2) theta_tilde`` (plus the decaying filter transient): linear
  in the error, so it converges from any theta_hat(0) in the projection interval wherever
  ``z1^2 / m^2`` is persistently exciting, i.e. for any sinusoid of nonzero amplitude. On a
  sinusoid ``z1^2 + z2^2 / Omega^2`` is constant, so at Omega_hat = Omega the mean rate is
  ``gamma / 2`` whatever the amplitude and frequency. ``Omega_hat = sqrt(theta_hat)``.
* **State** (observer with Omega_hat, bandwidth ``lam_obs``):
  ``w1_hat' = Omega_hat w2_hat + l1 (y - w1_hat)``, ``w2_hat' = -Omega_hat w1_hat + l2 (y - w1_hat)``
  with ``l1 = 2 lam_obs``, ``l2 = lam_obs^2 / Omega_hat - Omega_hat``: at Omega_hat = Omega its
  error has the double pole ``-lam_obs``; it converges to the true w as Omega_hat does.

Initial state from the guess (w_hat(0), Omega0): the filter starts at the steady state it would
have for the sinusoid that the guess describes (``z_k(0) = Re((j Omega0)^(k-1) F(j Omega0) A)`` with
the phasor ``A = w1_hat(0) - j w2_hat(0)``), so a correct guess starts without a transient.
docs/estimator.md gives the gains, the conditions and the measured convergence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

N_STATE = 6  # z1, z2, z3, theta_hat, w1_hat, w2_hat


@dataclass(frozen=True)
class EstimatorGains:
    filter_bandwidth: float = 1.0  # lam (rad/s)
    gain: float = 1.0  # gamma (1/s): mean rate of theta_hat's convergence is gamma / 2
    observer_bandwidth: float = 1.0  # lam_obs (rad/s)
    omega_min: float = 0.05  # projection interval of Omega_hat (rad/s)
    omega_max: float = 10.0
    rho: float = 1e-8  # normalisation floor (m^2): below it the estimate barely moves

    def check(self, where: str = "estimator") -> None:
        """InputError naming ``where`` unless every gain and bound is a finite positive number and
        omega_max is above omega_min."""
        from ..errors import InputError

        for name in ("filter_bandwidth", "gain", "observer_bandwidth", "omega_min", "omega_max", "rho"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise InputError(where, name, f"must be a finite positive number, got {v!r}")
        if not self.omega_max > self.omega_min:
            raise InputError(where, "omega_max", f"{self.omega_max!r} is not above omega_min {self.omega_min!r}")


class FrequencyEstimator:
    """The estimator above, batched over rows: ``eta`` is [B, 6], the measurement ``y`` [B]."""

    params = (0,)  # the index of Omega among the exosystem parameters (the only one)

    def __init__(self, gains: EstimatorGains | None = None):
        self.g = gains or EstimatorGains()
        self.g.check()

    def initial_state(self, w_hat0, omega0) -> torch.Tensor:
        """eta(0) from the guess: w_hat0 [B, 2], omega0 [B] (clipped to the projection interval)."""
        g = self.g
        w = torch.as_tensor(w_hat0, dtype=torch.float64).reshape(-1, 2)
        om = torch.as_tensor(omega0, dtype=torch.float64).reshape(-1).clamp(g.omega_min, g.omega_max)
        lam = g.filter_bandwidth
        jw = 1j * om.to(torch.complex128)
        F = lam**3 / (jw + lam) ** 3
        A = w[:, 0].to(torch.complex128) - 1j * w[:, 1].to(torch.complex128)
        z = [torch.real(jw**k * F * A) for k in range(3)]
        return torch.stack([*z, om**2, w[:, 0], w[:, 1]], dim=1)

    def omega(self, eta: torch.Tensor) -> torch.Tensor:
        """Omega_hat [B]."""
        g = self.g
        return eta[:, 3].clamp(g.omega_min**2, g.omega_max**2).sqrt()

    @staticmethod
    def w_hat(eta: torch.Tensor) -> torch.Tensor:
        """(w1_hat, w2_hat) [B, 2]."""
        return eta[:, 4:6]

    # what the closed loop asks of an estimator (the several-tone one's too, regsym.closed_loop.tone_estimator)
    @staticmethod
    def measure(w: torch.Tensor) -> torch.Tensor:
        """The measured signal y = w1 [B]."""
        return w[:, 0]

    def initial_guess(self, y0, omega0) -> torch.Tensor:
        """eta(0) from y(0) [B] and the guess omega0 [B, 1]: w_hat(0) = (y(0), 0)."""
        y0 = torch.as_tensor(y0, dtype=torch.float64).reshape(-1)
        om0 = torch.as_tensor(omega0, dtype=torch.float64).reshape(-1)
        return self.initial_state(torch.stack([y0, torch.zeros_like(y0)], 1), om0)

    def omegas(self, eta: torch.Tensor, clamp: bool = True) -> torch.Tensor:
        """Omega_hat as [B, 1] (one tone; always within the projection interval, ``clamp`` or not:
        the controller clamps it to the Solution's range)."""
        return self.omega(eta)[:, None]

    def rhs(self, eta: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """eta' [B, 6] given the measurement y [B]."""
        g = self.g
        lam, lo, hi = g.filter_bandwidth, g.omega_min**2, g.omega_max**2
        z1, z2, z3, th, w1h, w2h = eta.unbind(1)
        om = self.omega(eta)
        dz3 = lam**3 * (y - z1) - 3 * lam**2 * z2 - 3 * lam * z3
        m2 = g.rho + z1**2 + (z2 / om) ** 2
        dth = -g.gain * z1 * (z3 + th * z1) / m2
        dth = torch.where(((th <= lo) & (dth < 0)) | ((th >= hi) & (dth > 0)), torch.zeros_like(dth), dth)
        l1 = 2 * g.observer_bandwidth
        l2 = g.observer_bandwidth**2 / om - om
        innov = y - w1h
        return torch.stack([z2, z3, dz3, dth, om * w2h + l1 * innov, -om * w1h + l2 * innov], dim=1)


def run_on_signal(est: FrequencyEstimator, y_of_t, w_hat0, omega0, *, T: float, dt: float, noise=None) -> dict:
    """The estimator alone, by RK4 on a measured signal ``y_of_t(t) -> [B]`` (a function of time);
    ``noise`` [steps, B] is added to y, held over each step. Returns times [S+1] and Omega_hat,
    w_hat [S+1, B(, 2)]."""
    steps = int(round(T / dt))
    eta = est.initial_state(w_hat0, omega0)
    ts, oms, ws = [0.0], [est.omega(eta)], [est.w_hat(eta).clone()]
    for k in range(steps):
        t = k * dt
        n = 0.0 if noise is None else torch.as_tensor(noise[k], dtype=torch.float64)
        y = lambda s, n=n: torch.as_tensor(y_of_t(s), dtype=torch.float64) + n  # noqa: E731
        k1 = est.rhs(eta, y(t))
        k2 = est.rhs(eta + 0.5 * dt * k1, y(t + 0.5 * dt))
        k3 = est.rhs(eta + 0.5 * dt * k2, y(t + 0.5 * dt))
        k4 = est.rhs(eta + dt * k3, y(t + dt))
        eta = eta + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ts.append((k + 1) * dt)
        oms.append(est.omega(eta))
        ws.append(est.w_hat(eta).clone())
    return {"t": np.array(ts), "omega": torch.stack(oms).numpy(), "w_hat": torch.stack(ws).numpy()}
