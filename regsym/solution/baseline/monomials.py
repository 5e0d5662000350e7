"""Homogeneous polynomials in the exosystem's states: the basis a Taylor series is stored in.

A degree-d polynomial in nw variables is a vector of coefficients on the monomials
``w^e = w_1^e_1 ... w_nw^e_nw`` with ``|e| = d``, in the order of :func:`exponents` (for two
variables ``w1^(d-j) w2^j``, j = 0..d). For a linear exosystem ``w' = S w`` the Lie derivative
maps degree-d polynomials to degree-d polynomials: :func:`lie_matrix` is that map in this basis.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np
import torch


@functools.cache
def exponents(nw: int, d: int) -> np.ndarray:
    """[n_mon, nw] the exponents of the degree-d monomials in nw variables, in the order of
    itertools.combinations_with_replacement (two variables: (d, 0), (d-1, 1), ..., (0, d))."""
    out = np.zeros((count(nw, d), nw), dtype=int)
    for row, combo in enumerate(itertools.combinations_with_replacement(range(nw), d)):
        for i in combo:
            out[row, i] += 1
    out.setflags(write=False)
    return out


@functools.cache
def _exponent_tensor(nw: int, d: int) -> torch.Tensor:
    """:func:`exponents` as a tensor (an index)."""
    return torch.tensor(exponents(nw, d))


def count(nw: int, d: int) -> int:
    """The number of degree-d monomials in nw variables, C(d + nw - 1, nw - 1)."""
    return math.comb(d + nw - 1, nw - 1)


def monomials(w: torch.Tensor, d: int) -> torch.Tensor:
    """[..., n_mon]: the degree-d monomials of w [..., nw] (real or complex)."""
    nw = w.shape[-1]
    if nw == 2:  # the one-tone basis, w1^(d-j) w2^j, as every one-tone Solution was computed
        w1, w2 = w[..., 0], w[..., 1]
        return torch.stack([w1 ** (d - j) * w2**j for j in range(d + 1)], dim=-1)
    E = _exponent_tensor(nw, d)
    ones = torch.ones((*w.shape, 1), dtype=w.dtype)
    powers = torch.cat([ones, w.unsqueeze(-1).expand(*w.shape, d).cumprod(-1)], dim=-1) if d else ones
    out = powers[..., 0, E[:, 0]]  # [..., n_mon]: w_i^(e_i) multiplied variable by variable
    for i in range(1, nw):
        out = out * powers[..., i, E[:, i]]
    return out


def evaluate(*coefs: list, w: torch.Tensor) -> list[torch.Tensor]:
    """For each polynomial (a list over degrees of coefficients [K, n_mon(d)]) its value at w:
    [..., K] each, the monomials computed once for all of them."""
    out = [monomials(w, 0) @ torch.as_tensor(c[0], dtype=w.dtype).T for c in coefs]
    for d in range(1, max(len(c) for c in coefs)):
        m = monomials(w, d)
        out = [o + m @ torch.as_tensor(c[d], dtype=w.dtype).T if d < len(c) else o for o, c in zip(out, coefs)]
    return out


def evaluate_on_rays(*coefs: list, directions: torch.Tensor, t: torch.Tensor) -> list[torch.Tensor]:
    """For each polynomial its value at w = t_n u_(n mod D) (``directions`` u [D, nw], ``t`` [N], N a
    multiple of D; real or complex): ``sum_d t^d p_d(u)``, the degree-d parts evaluated once at the
    D directions (a homogeneous p_d grows as t^d along a ray), not at the N points."""
    reps = len(t) // len(directions)
    assert reps * len(directions) == len(t), "t must hold a whole number of turns over the directions"
    out = []
    for c in coefs:
        on_dirs = torch.stack(evaluate_parts(c, directions))  # [D_deg, D, K]
        powers = torch.cat([torch.ones_like(t)[None], t[None].expand(len(c) - 1, -1).cumprod(0)])[..., None]
        out.append((on_dirs.to(t.dtype).repeat(1, reps, 1) * powers).sum(0))
    return out


def evaluate_parts(coefs: list, w: torch.Tensor) -> list[torch.Tensor]:
    """Each degree's part of a polynomial at w: [..., K] per degree."""
    return [monomials(w, d) @ torch.as_tensor(c, dtype=w.dtype).T for d, c in enumerate(coefs)]


def exo_matrix(nw: int, tones, omegas) -> np.ndarray:
    """S [nw, nw] of the exosystem ``w' = S w``: each tone (i, j) with frequency Om,
    ``w_i' = Om w_j, w_j' = -Om w_i``; the other states (biases) constant."""
    S = np.zeros((nw, nw))
    for (i, j), om in zip(tones, np.atleast_1d(omegas)):
        S[i, j], S[j, i] = om, -om
    return S


def lie_matrix(d: int, S) -> np.ndarray:
    """L_s on homogeneous degree-d polynomials in the basis of :func:`exponents`, for ``w' = S w``
    (``S`` a matrix, or a number: one tone's frequency Omega, S = [[0, Omega], [-Omega, 0]]):
    ``L_s w^e = sum_i e_i w^(e - e_i) (S w)_i``."""
    S = exo_matrix(2, [[0, 1]], [S]) if np.ndim(S) == 0 else np.asarray(S, dtype=float)
    nw = S.shape[0]
    E = exponents(nw, d)
    index = {tuple(e): k for k, e in enumerate(E.tolist())}
    L = np.zeros((len(E), len(E)))
    for col, e in enumerate(E.tolist()):
        for i in range(nw):
            if e[i] == 0:
                continue
            for j in np.flatnonzero(S[i]):
                f = list(e)
                f[i] -= 1
                f[j] += 1
                L[index[tuple(f)], col] += S[i, j] * e[i]
    return L


def composition_matrix(d: int, R) -> np.ndarray:
    """q -> q(R w) on homogeneous degree-d polynomials in the basis of :func:`exponents`, for
    ``w+ = R w`` (discrete time: the unknown one step ahead): column k holds the coefficients of
    the k-th monomial at R w, ``prod_i (sum_j R_ij w_j)^(e_i)``, expanded exactly."""
    R = np.asarray(R, dtype=float)
    nw = R.shape[0]
    E = exponents(nw, d)
    index = {tuple(e): k for k, e in enumerate(E.tolist())}
    P = np.zeros((len(E), len(E)))
    for col, e in enumerate(E.tolist()):
        poly = {(0,) * nw: 1.0}  # exponent -> coefficient
        for i, power in enumerate(e):
            for _ in range(power):  # times (R w)_i = sum_j R_ij w_j
                nxt: dict = {}
                for f, c in poly.items():
                    for j in np.flatnonzero(R[i]):
                        g = list(f)
                        g[j] += 1
                        nxt[tuple(g)] = nxt.get(tuple(g), 0.0) + c * R[i, j]
                poly = nxt
        for f, c in poly.items():
            P[index[f], col] += c
    return P
