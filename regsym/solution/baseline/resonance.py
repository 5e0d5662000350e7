"""The Taylor series' resonance screen: each degree's operator against the plant's zeros.

On degree d the series solves ``A0 c + A1 c L^T + A2 c (L^2)^T = -q`` (A_k the rows' Jacobians at
the trim with respect to sigma, its L_s and its L_s^2; L the exosystem's operator on degree-d
monomials: the Lie derivative, or in discrete time the composition q -> q(R w)). Where ``v`` is an
eigenvector of L with eigenvalue lam, the operator maps ``x v^T`` to ``(A0 + lam A1 + lam^2 A2) x
v^T``: it is singular exactly where an eigenvalue of L is a zero of the pencil
``P(z) = A0 + z A1 + z^2 A2`` (the transmission zeros of the linearised rows, in continuous time
the zero dynamics' eigenvalues, in discrete time its poles in the z-plane). :func:`degree_screen`
reports, per degree, the regime (regular, a family, or no steady state) and the nearest pair (an
eigenvalue of L, a zero of P), so that a near resonance shows before it breaks a solve.
Numerics only."""

from __future__ import annotations

import numpy as np
from scipy.linalg import eig

ZERO_CUT = 1e12  # a generalized eigenvalue beyond this modulus is infinite (a singular A2 or A1)


def pencil_zeros(A: list) -> np.ndarray:
    """The finite z where ``A0 + z A1 + z^2 A2`` is singular: the quadratic eigenvalue problem in
    companion form, [[0, I], [-A0, -A1]] y = z [[I, 0], [0, A2]] y (where A2 = 0 the linear pencil
    A0 + z A1); infinite ones (a singular leading matrix) left out."""
    A0, A1, A2 = (np.asarray(a, dtype=float) for a in A)
    K = len(A0)
    if not np.any(A2):
        z = eig(A0, -A1, right=False)
    else:
        top = np.hstack([np.zeros((K, K)), np.eye(K)])
        Acomp = np.vstack([top, np.hstack([-A0, -A1])])
        Bcomp = np.block([[np.eye(K), np.zeros((K, K))], [np.zeros((K, K)), A2]])
        z = eig(Acomp, Bcomp, right=False)
    z = np.asarray(z, dtype=complex)
    return z[np.isfinite(z) & (np.abs(z) < ZERO_CUT)]


def nearest_resonance(zeros: np.ndarray, L: np.ndarray) -> dict | None:
    """The eigenvalue of L nearest a zero of the pencil: {"eigenvalue": [re, im], "zero": [re, im],
    "distance": |lam - z| / max(1, |z|)}; None where the pencil has no finite zero."""
    if not len(zeros):
        return None
    lam = np.linalg.eigvals(np.asarray(L, dtype=float))
    gap = np.abs(lam[:, None] - zeros[None, :]) / np.maximum(1.0, np.abs(zeros))[None, :]
    i, j = np.unravel_index(int(np.argmin(gap)), gap.shape)
    return {
        "eigenvalue": [float(lam[i].real), float(lam[i].imag)],
        "zero": [float(zeros[j].real), float(zeros[j].imag)],
        "distance": float(gap[i, j]),
    }


def degree_screen(d: int, s: np.ndarray, zeros: np.ndarray, L: np.ndarray, null_dim: int, consistent: bool) -> dict:
    """One degree's line of the screen: its regime ("regular"; "family": a null space of
    ``null_dim`` directions whose equations are consistent; "resonant": no solution), the
    smallest singular value of its operator absolute and relative to the largest, and the
    nearest (eigenvalue of L, zero) pair (:func:`nearest_resonance`)."""
    regime = "regular" if not null_dim else ("family" if consistent else "resonant")
    out = {
        "degree": d,
        "regime": regime,
        "smallest_singular_value": float(s[-1]),
        "relative": float(s[-1] / s[0]) if s[0] > 0 else 0.0,
        "nearest_resonance": nearest_resonance(zeros, L),
    }
    if null_dim:
        out["null_dim"] = int(null_dim)
    return out


def show_complex(pair) -> str:
    """[re, im] as text, a part at round-off of the other left out: "-1", "0.3+1.2i", "2i"."""
    re, im = (float(v) for v in pair)
    tiny = 1e-12 * max(1.0, abs(complex(re, im)))
    if abs(im) <= tiny:
        return f"{re:.6g}"
    if abs(re) <= tiny:
        return f"{im:.6g}i"
    return f"{re:.6g}{im:+.6g}i"


def plant_regime(meta: dict) -> str:
    """The regime of the plant's regulator equations: square (as many inputs as outputs), or
    under-determined (more inputs: a family of steady states, the least-norm member solved;
    more outputs than inputs is refused when the model is loaded)."""
    m, p = len(meta["inputs"]), int(meta["errors"])
    if m == p:
        return f"square ({m} input(s), {p} output(s))"
    return f"under-determined ({m} inputs for {p} output(s): {m - p} free input direction(s), the least-norm member)"
