"""The Fourier series in the phase of an orbit, and its one batched evaluation.

On the exosystem's orbit ``w = r (cos theta, -sin theta)`` (:func:`regsym.solution.steady.orbit_w`) a
steady state is periodic in the phase theta. Its samples X [K, M] at theta_j = 2 pi j / M are
those of one real series X(theta) = A_0 + sum_n A_n cos(n theta) + A_{N + n} sin(n theta),
n = 1..N: the coefficients A (:func:`real_fourier_coefficients`), those of its phase derivatives
(:func:`fourier_derivative`), and :func:`fourier_series`, the series' values at any phases, many
series at once and on any device. The orbit collocation's interpolant
(:func:`regsym.solution.baseline.orbit.interpolate`, which the disc collocation and the bounded trajectory
use too) and the grid's feedforward along every cell's orbit (:mod:`regsym.closed_loop.grid.run`) are that one
evaluation. Imports numpy and torch only.
"""

from __future__ import annotations

import numpy as np
import torch


def fourier_coefficients(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, c_k) with X[..., j] = sum_k c_k exp(i k theta_j), k = -N..N (samples on the last axis)."""
    M = X.shape[-1]
    return np.fft.fftfreq(M, d=1.0 / M), np.fft.fft(X, axis=-1) / M


def real_fourier_coefficients(X: np.ndarray) -> np.ndarray:
    """[..., M] samples at theta_j = 2 pi j / M -> [..., 2N + 1] coefficients A on the real basis of
    :func:`fourier_basis`: X(theta) = A[..., 0] + sum_n A[..., n] cos(n theta) + A[..., N + n] sin(n theta),
    n = 1..N, N = M // 2 (from :func:`fourier_coefficients`). M = 2N + 1 (odd, as every solver of
    regsym writes) gives M coefficients; an even M = 2N its Nyquist term, k = -N, whole in the
    harmonic N (the interpolant fftfreq's ordering gives)."""
    M = X.shape[-1]
    _, c = fourier_coefficients(X)
    cn = c[..., 1 : (M - 1) // 2 + 1]  # k = 1..N with a partner c_{-k}, their conjugate
    if M % 2:
        return np.concatenate([np.real(c[..., :1]), 2 * np.real(cn), -2 * np.imag(cn)], axis=-1)
    ny = c[..., M // 2 : M // 2 + 1]  # k = -N: Re(c e^{-i N theta}) = Re(c) cos(N theta) + Im(c) sin(N theta)
    return np.concatenate([np.real(c[..., :1]), 2 * np.real(cn), np.real(ny), -2 * np.imag(cn), np.imag(ny)], axis=-1)


def fourier_derivative(A: np.ndarray, order: int) -> np.ndarray:
    """The coefficients (last axis, as :func:`real_fourier_coefficients`) of the ``order``-th
    theta-derivative of the series A."""
    N = (A.shape[-1] - 1) // 2
    n = np.arange(1, N + 1)
    a, b = A[..., 1 : N + 1], A[..., N + 1 :]
    for _ in range(order):
        a, b = n * b, -n * a
    return np.concatenate([np.zeros_like(A[..., :1]), a, b], axis=-1)


def truncate_harmonics(A: np.ndarray, N: int) -> np.ndarray:
    """Coefficients [..., 2n + 1] written with N harmonics (dropping or zero-padding the highest)."""
    n = (A.shape[-1] - 1) // 2
    m = min(n, N)
    out = np.zeros(A.shape[:-1] + (2 * N + 1,))
    out[..., : m + 1] = A[..., : m + 1]
    out[..., N + 1 : N + 1 + m] = A[..., n + 1 : n + 1 + m]
    return out


def fourier_basis(theta, N: int) -> torch.Tensor:
    """Phases [...] (numpy or torch) -> [..., 2N + 1]: 1, cos(n theta), sin(n theta), n = 1..N."""
    th = torch.as_tensor(
        theta,
        dtype=torch.float64,  # numpy phases: the CPU's (a feedforward being built)
        device=theta.device if isinstance(theta, torch.Tensor) else "cpu",
    )
    a = th[..., None] * torch.arange(1, N + 1, dtype=torch.float64, device=th.device)
    return torch.cat([torch.ones_like(th)[..., None], torch.cos(a), torch.sin(a)], dim=-1)


def fourier_series(theta, coefficients: torch.Tensor) -> torch.Tensor:
    """The series at phases theta [..., P] (numpy or torch): [..., P, n] for ``coefficients``
    [..., 2N + 1, n], n series on the real basis of :func:`fourier_basis` (coefficient index first,
    each series a column; leading axes batch, broadcast against theta's). The one evaluation of
    regsym's phase series, float64 on theta's device (the CPU for numpy phases), which the
    coefficients must be on."""
    return fourier_basis(theta, (coefficients.shape[-2] - 1) // 2) @ coefficients
