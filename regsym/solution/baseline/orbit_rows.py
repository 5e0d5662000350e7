"""The collocation rows of one orbit and their exact Jacobian, without solving them.

On a harmonic exosystem's orbit ``w(theta) = R (cos theta, -sin theta)`` the Lie derivative is
``omega d/dtheta``: sigma at M (odd) equispaced phases, its derivatives by the spectral matrices
(in discrete time the interpolant one step ahead), and the generated residual mapped over the
nodes by CasADi, with its Jacobian by AD at each node assembled by the derivative matrices'
structure. :mod:`.orbit` solves these rows (Newton, Ipopt, continuation in the radius);
:mod:`regsym.solution.orbit_check` takes one Newton step of them from a Solution to measure its
error. NumPy and CasADi only (no torch: an ``eval`` imports this)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ...symbolic.generated import Generated
from ..steady import orbit_w


def diff_matrix(M: int) -> np.ndarray:
    """Spectral d/dtheta on M (odd) equispaced nodes of [0, 2 pi)."""
    k = np.fft.fftfreq(M, d=1.0 / M)
    return np.real(np.fft.ifft(1j * k[:, None] * np.fft.fft(np.eye(M), axis=0), axis=0))


def shift_matrix(M: int, angle: float) -> np.ndarray:
    """The spectral interpolant on M (odd) equispaced nodes of [0, 2 pi) evaluated at each node's
    phase plus ``angle``: the node values one step ahead of a tone sampled at that angle per step."""
    k = np.fft.fftfreq(M, d=1.0 / M)
    return np.real(np.fft.ifft(np.exp(1j * k * angle)[:, None] * np.fft.fft(np.eye(M), axis=0), axis=0))


_TEMPLATES: dict = {}  # (generated code, formulation, M) -> (rows, node Jacobians): collocation_template
_NODE_JACOBIANS: dict = {}  # (generated code, formulation) -> node_jacobians
_TEMPLATE_LIMIT = 32  # kept at most (a training's validation meets a few M per formulation)


def node_jacobians(gen: Generated, form: str):
    """The generated residual's Jacobians at one node with respect to sigma, d1 and d2 (each R x K),
    a CasADi Function of (sigma, d1, d2, w, mu) derived by AD once per (generated code, formulation)
    (the orbit's templates and every torus of a continuation map it over their nodes)."""
    key = (str(gen.folder), gen.code_hash, form)
    if key not in _NODE_JACOBIANS:
        F = gen.casadi(f"{form}_residual")
        sig, d1, d2 = (ca.MX.sym(n, F.size1_in(i)) for i, n in enumerate(("sig", "d1", "d2")))
        wp, mp = ca.MX.sym("w", F.size1_in(3)), ca.MX.sym("mu", F.size1_in(4))
        rp = F(sig, d1, d2, wp, mp)
        nodes = ca.Function("node", [sig, d1, d2, wp, mp], [ca.jacobian(rp, v) for v in (sig, d1, d2)])
        _remember(_NODE_JACOBIANS, key, nodes)
    return _NODE_JACOBIANS[key]


def _remember(cache: dict, key: tuple, value) -> None:
    """Keep ``value`` in ``cache`` under ``key``, its oldest entry dropped past _TEMPLATE_LIMIT."""
    if len(cache) >= _TEMPLATE_LIMIT:
        cache.pop(next(iter(cache)))
    cache[key] = value


def structured_jacobian(node_map, Xm: np.ndarray, L1: np.ndarray, L2: np.ndarray, W, MU) -> np.ndarray:
    """d rows / d x [M R, M K], node-major on both sides, of the rows F(sigma_p, (X L1^T)_p, (X L2^T)_p)
    at the M nodes (the columns of Xm [K, M]): diag(A0) + A1 (L1 x I) + A2 (L2 x I), the node
    Jacobians A0, A1, A2 from ``node_map`` (:func:`node_jacobians` mapped over the M nodes). Each
    node's rows depend on its own sigma and, through the derivative matrices, on every node's."""
    K, M = Xm.shape
    A = [np.array(a) for a in node_map(Xm, Xm @ L1.T, Xm @ L2.T, W, MU)]
    R = A[0].shape[0]
    A0, A1, A2 = (a.reshape(R, M, K).transpose(1, 0, 2) for a in A)  # [M, R, K] each
    J = np.einsum("pik,pq->piqk", A1, L1) + np.einsum("pik,pq->piqk", A2, L2)
    J[np.arange(M), :, np.arange(M), :] += A0
    return J.reshape(M * R, M * K)


def collocation_template(gen: Generated, form: str, M: int):
    """(rows, node Jacobians) on M nodes: the residual mapped over the nodes as a CasADi Function of
    (X, W, MU, A1, A2) with the phase derivatives d1 = Xm A1, d2 = Xm A2 (Xm the K x M node values),
    and :func:`node_jacobians` mapped over the nodes; built once per (generated code, formulation,
    M) and reused for every orbit, radius and mu (the continuation in the radius and a validation's
    orbits meet the same M many times)."""
    key = (str(gen.folder), gen.code_hash, form, M)
    if key not in _TEMPLATES:
        K = len(gen.formulation(form)["sigma"])
        F = gen.casadi(f"{form}_residual")
        X = ca.MX.sym("X", K * M)
        W, MU = ca.MX.sym("W", F.size1_in(3), M), ca.MX.sym("MU", F.size1_in(4), M)
        A1, A2 = ca.MX.sym("A1", M, M), ca.MX.sym("A2", M, M)
        Xm = ca.reshape(X, K, M)
        r = ca.vec(F.map(M)(Xm, ca.mtimes(Xm, A1), ca.mtimes(Xm, A2), W, MU))
        node = node_jacobians(gen, form).map(M)
        _remember(_TEMPLATES, key, (ca.Function("g", [X, W, MU, A1, A2], [r]), node))
    return _TEMPLATES[key]


class OrbitRows:
    """The collocation system on one orbit: :func:`collocation_template`'s Functions at the orbit's
    nodes, radius, mu and frequency; ``L1``, ``L2`` the matrices that give the nodes' d1 and d2
    (X L1^T, X L2^T for the node values X [K, M])."""

    def __init__(self, gen: Generated, form: str, M: int, R: float, omega: float, mu: np.ndarray):
        self.M, self.K = M, len(gen.formulation(form)["sigma"])
        theta = 2 * np.pi * np.arange(M) / M
        self.theta = theta
        if gen.discrete:  # one step ahead: the interpolant at each node's phase plus the step's angle
            L1, L2 = shift_matrix(M, omega), np.zeros((M, M))
        else:
            D = diff_matrix(M)
            L1, L2 = omega * D, omega * omega * (D @ D)
        self.L1, self.L2 = L1, L2
        G, self._node = collocation_template(gen, form, M)
        self._w, self._mu = ca.DM(orbit_w(R, theta).T), ca.DM(np.repeat(mu[:, None], M, axis=1))
        self._data = [self._w, self._mu, ca.DM(L1.T), ca.DM(L2.T)]
        self.rows = int(G.size1_out(0))
        self._rows = G
        self._f = None

    @property
    def f(self):
        """The rows as a CasADi Function of the nodes (Ipopt's constraints), built on first use: a
        Newton solve or the orbit check needs only :meth:`fun` and :meth:`jac`."""
        if self._f is None:
            X = ca.MX.sym("X", self.K * self.M)
            self._f = ca.Function("g", [X], [self._rows(X, *self._data)])
        return self._f

    def fun(self, x):
        """The rows [M R] at the node values x (node-major: X [K, M] raveled in Fortran order)."""
        return np.array(self._rows(x, *self._data)).ravel()

    def jac(self, x):
        """d rows / d x [M R, M K] (:func:`structured_jacobian`)."""
        return structured_jacobian(
            self._node, x.reshape((self.K, self.M), order="F"), self.L1, self.L2, self._w, self._mu
        )
