"""Torus collocation: the steady state on one invariant torus of an exosystem of several tones.

An exosystem of T tones (2 x 2 blocks ``[[0, Om_k], [-Om_k, 0]]``) and B constant biases moves on
the torus ``|(w_i, w_j)_k| = R_k``, biases fixed: ``w(theta)`` puts tone k at
``R_k (cos theta_k, -sin theta_k)``, and the Lie derivative along the flow is
``L_s = sum_k Om_k d/dtheta_k``. The steady state is a function of the T phases, periodic in each:
the unknowns are the values of sigma on a grid of ``M = 2N + 1`` equispaced phases per tone (a
trigonometric interpolant of degree N in each phase), the derivatives exact for that interpolant
(the Kronecker sum of the one-tone spectral matrices, :func:`regsym.solution.baseline.orbit_rows.diff_matrix`).
Commensurate and incommensurate frequencies alike: nothing but the phases' grid is assumed.

As on one orbit (:mod:`.orbit`): CasADi maps the generated residual over the nodes; the Jacobian is
assembled by its structure (each node's derivatives by CasADi's AD, coupled through L_s and L_s^2);
damped Newton (or Ipopt) solves the square system; the torus is reached
by continuation from the trim (every radius and bias scaled up together); N is doubled until the
interpolant changes by less than ``tol`` relative to each unknown's size. The grid has M^T nodes
and the Jacobian is dense: N is capped by ``n_max`` and the Jacobian by ``MAX_JACOBIAN`` entries
(two tones of three unknowns: 9 x 9 nodes at the start, at most 33 x 33 by default; three tones
start at 5 x 5 x 5 and reach 9 x 9 x 9).

Small divisors: at the trim the linearised equations decouple by harmonic (k_1, ..., k_T) into
``(A0 + i lam A1 - lam^2 A2) c = q`` with ``lam = sum_k k_t Om_t``; where that matrix is nearly
singular for a harmonic of the grid (a combination of the frequencies meets a transmission zero of
the plant) the steady state is nearly resonant. The smallest singular value over the grid's
harmonics, relative to the largest, and its harmonic are recorded (metrics ``small_divisor``), and
a singular one is refused by name.
"""

from __future__ import annotations

import itertools
import math
import time
import warnings

import casadi as ca
import numpy as np

from ...errors import NumericalError, OptionError, RangeWarning
from ...symbolic.generated import Generated
from ..protocol import Region, Solution, array_error, check_shape, layout_dims, register, residual, steady_state
from ..solvability import check_anchor
from ..steady import mu_vector, torus_w, trim
from .common import check_config_mu, check_square, check_tone_frequencies, newton_solve, tone_frequencies
from .orbit import MAX_CONTINUATION_STEPS, SOLVERS, relative_change
from .orbit_rows import diff_matrix, node_jacobians, structured_jacobian

SINGULAR_RTOL = 1e-11  # a harmonic whose linearised operator has s_min <= this * s_max: resonant, refused
MAX_JACOBIAN = 5e7  # entries of the dense Jacobian (unknowns x nodes, squared; 400 MB each copy) refused above


def torus_phases(tones, w: np.ndarray) -> np.ndarray:
    """[N, T] each tone's phase atan2(-w_j, w_i) (the inverse of :func:`torus_w` in the phases)."""
    w = np.atleast_2d(w)
    return np.column_stack([np.arctan2(-w[:, j], w[:, i]) for i, j in tones])


def grid_phases(M: int, T: int) -> np.ndarray:
    """[M^T, T] the grid's phases, the first tone's varying slowest (C order of [K, M, ..., M])."""
    th = 2 * np.pi * np.arange(M) / M
    return np.array(list(itertools.product(th, repeat=T)))


def lie_matrix(M: int, omegas) -> np.ndarray:
    """L_s = sum_k Om_k d/dtheta_k on the grid's values (C order): the Kronecker sum of the
    one-tone spectral matrices."""
    T = len(omegas)
    D, eye = diff_matrix(M), np.eye(M)
    L = np.zeros((M**T, M**T))
    for k, om in enumerate(omegas):
        factors = [D if t == k else eye for t in range(T)]
        term = factors[0]
        for f in factors[1:]:
            term = np.kron(term, f)
        L += om * term
    return L


def interpolate(nodes: np.ndarray, omegas, phases: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sigma, L_s sigma, L_s^2 sigma) [N, K] at phases [N, T] of the trigonometric interpolant of
    ``nodes`` [K, M, ..., M]: the grid's discrete Fourier coefficients summed at the points, the
    derivatives those of each harmonic exp(i k.theta), times i lam and -lam^2 (lam = k.Om)."""
    K, T = nodes.shape[0], nodes.ndim - 1
    M = nodes.shape[1]
    C = np.fft.fftn(nodes, axes=tuple(range(1, T + 1))) / M**T  # [K, M, .., M]
    k = np.fft.fftfreq(M, d=1.0 / M)
    lam = sum(np.asarray(om) * k.reshape([-1 if a == t else 1 for a in range(T)]) for t, om in enumerate(omegas))
    stacked = np.stack([C, 1j * lam * C, -(lam**2) * C])  # [3, K, M, .., M]
    phases = np.atleast_2d(phases)
    out = stacked.reshape(3 * K, *C.shape[1:])  # [3K, M, .., M]; then [N, 3K, M, ..] as phases are summed
    for t in range(T - 1, -1, -1):  # the last phase axis summed with exp(i k theta_t) at each point
        E = np.exp(1j * phases[:, t, None] * k[None, :])  # [N, M]
        out = np.einsum("...m,nm->n...", out, E) if t == T - 1 else np.einsum("n...m,nm->n...", out, E)
    out = np.real(out).reshape(len(phases), 3, K)
    return out[:, 0], out[:, 1], out[:, 2]


@register("torus")
class TorusSolution(Solution):
    required_arrays = ("nodes", "radii", "omegas", "mu", "bias")

    @property
    def radii(self) -> np.ndarray:
        """[T] each tone's radius."""
        return np.atleast_1d(np.asarray(self.arrays["radii"], dtype=float))

    def valid(self, w, mu):
        """[N] bool: on the torus (each tone's radius to 1e-9 relative), at the biases' values and
        the Solution's mu."""
        tones, biases = self.gen.tones, self.gen.biases
        w, mu = np.atleast_2d(w), np.atleast_2d(mu)
        ok = np.ones(len(w), dtype=bool)
        for (i, j), R in zip(tones, self.radii):
            ok &= np.abs(np.hypot(w[:, i], w[:, j]) - R) <= 1e-9 * max(1.0, R)
        for b, v in zip(biases, np.atleast_1d(self.arrays["bias"])):
            ok &= np.abs(w[:, b] - v) <= 1e-9 * max(1.0, abs(float(v)))
        m = np.asarray(self.arrays["mu"], dtype=float)
        return ok & np.all(np.abs(mu - m) <= 1e-9 * np.maximum(1.0, np.abs(m)), axis=1)

    def describe_validity(self):
        """The torus and mu the Solution is valid on, in words."""
        tones, biases = self.gen.tones, self.gen.biases
        names = self.gen.meta["exo_states"]
        parts = [f"|({names[i]}, {names[j]})| = {R:g}" for (i, j), R in zip(tones, self.radii)]
        parts += [f"{names[b]} = {float(v):g}" for b, v in zip(biases, np.atleast_1d(self.arrays["bias"]))]
        return f"the torus {', '.join(parts)} at mu = {self.arrays['mu'].tolist()}"

    def region(self) -> Region:
        """The torus at the Solution's mu: one tone without biases is the orbit of its radius;
        several have no single radius (Region.radius None)."""
        mu = np.asarray(self.arrays["mu"], dtype=float)
        return Region(float(self.radii[0]) if self.gen.one_tone else None, True, mu, mu)

    def reference_points(self, n_phase: int = 128) -> tuple[np.ndarray, np.ndarray]:
        """4 n_phase points on its torus (phase vectors drawn at random, seed 3) at its mu."""
        T = len(self.gen.tones)
        phases = np.random.default_rng(3).uniform(0, 2 * np.pi, size=(4 * n_phase, T))
        nw = len(self.gen.meta["exo_states"])
        w = torus_w(self.gen.tones, self.gen.biases, nw, self.radii, np.atleast_1d(self.arrays["bias"]), phases)
        return w, np.repeat(np.atleast_1d(self.arrays["mu"])[None].astype(float), len(w), 0)

    def numpy_jet(self, w, mu):
        """(sigma, d1, d2) [N, K] at w: the interpolant at each point's phases."""
        tones = self.gen.tones
        return interpolate(self.arrays["nodes"], np.atleast_1d(self.arrays["omegas"]), torus_phases(tones, w))

    def tensor_jet(self, w, mu):
        """:meth:`numpy_jet` as float64 tensors."""
        import torch

        return tuple(torch.as_tensor(a) for a in self.numpy_jet(w.numpy(), mu.numpy()))

    def check_layout(self, where) -> None:
        """Refuse nodes that are not [K, M, .., M] (one axis per tone), radii and omegas not one per
        tone, biases not one per bias state."""
        K, _, _ = layout_dims(self)
        tones, biases = self.gen.tones, self.gen.biases
        T = len(tones)
        nodes = self.arrays["nodes"]
        M = nodes.shape[1] if nodes.ndim == T + 1 else 0
        check_shape(self, where, "nodes", (K, *([M] * T)))
        if M < 1 or M % 2 == 0:
            raise array_error(where, "nodes", f"has {M} phases per tone: an odd number (2N + 1) is collocated")
        check_shape(self, where, "radii", (T,))
        check_shape(self, where, "omegas", (T,))
        check_shape(self, where, "bias", (len(biases),))
        if np.any(self.arrays["radii"] < 0):
            raise array_error(where, "radii", "must be >= 0")
        _, p, _ = layout_dims(self)
        check_shape(self, where, "mu", (p,))
        mu = check_config_mu(self, where)
        radii = self.config.get("radii")
        if not (isinstance(radii, list) and len(radii) == T and np.allclose(radii, self.radii, rtol=1e-12, atol=0)):
            raise array_error(where, "radii", f"{self.radii.tolist()} does not match the config's radii {radii}")
        names = self.gen.meta["exo_states"]
        cfg_bias = self.config.get("bias")
        want = {names[b]: float(v) for b, v in zip(biases, np.atleast_1d(self.arrays["bias"]))}
        if not (isinstance(cfg_bias, dict) and cfg_bias == want):
            raise array_error(where, "bias", f"{want} does not match the config's bias {cfg_bias}")
        check_tone_frequencies(self, where, "omegas", mu)


class _TorusCollocation:
    """The collocation system on one torus, built once per (M, radii, biases) with CasADi; the
    interface of :class:`.orbit._Collocation` (K, M nodes, f, fun, jac) for Newton and Ipopt."""

    def __init__(self, gen: Generated, form: str, M: int, radii, bias_values, omegas, mu: np.ndarray):
        tones, biases = gen.tones, gen.biases
        T = len(tones)
        self.K, self.M = len(gen.formulation(form)["sigma"]), M**T
        self.shape = (self.K, *([M] * T))
        L = lie_matrix(M, omegas)
        w = torus_w(tones, biases, len(gen.meta["exo_states"]), radii, bias_values, grid_phases(M, T))
        self.L, self.L2 = L, L @ L
        res = gen.casadi(f"{form}_residual")
        W = ca.DM(w.T)
        MU = ca.DM(np.repeat(mu[:, None], self.M, axis=1))
        X = ca.MX.sym("X", self.K * self.M)
        Xm = ca.reshape(X, self.K, self.M)  # column p: the unknowns at node p
        r = ca.vec(res.map(self.M)(Xm, ca.mtimes(Xm, ca.DM(L.T)), ca.mtimes(Xm, ca.DM(self.L2.T)), W, MU))
        self.f = ca.Function("g", [X], [r])
        self._node = node_jacobians(gen, form).map(self.M)  # the Jacobian by its structure
        self._w, self._mu = W, MU

    def fun(self, x):
        return np.array(self.f(x)).ravel()

    def jac(self, x):
        """d rows / d x [M R, M K], node-major on both sides (:func:`.orbit_rows.structured_jacobian`)."""
        return structured_jacobian(
            self._node, x.reshape((self.K, self.M), order="F"), self.L, self.L2, self._w, self._mu
        )

    def solve(self, X0: np.ndarray, tol: float, solver: str):
        """(nodes [K, M, .., M], iterations, residual)."""
        x0 = X0.reshape(self.K, self.M).ravel(order="F")
        if solver == "ipopt":
            from .nlp import solve_collocation

            x, info = solve_collocation(self, x0, tol, "none")
            its, res = info["iterations"], info["residual"]
        else:
            x, its, res = newton_solve(self.fun, self.jac, x0, tol=tol)
        return x.reshape((self.K, self.M), order="F").reshape(self.shape), its, res


def jacobian_entries(K: int, M: int, T: int) -> float:
    """The dense collocation Jacobian's entries for K unknowns on M phases per tone, T tones."""
    return float(K * M**T) ** 2


def small_divisor(gen: Generated, form: str, sig_trim: np.ndarray, mu: np.ndarray, omegas, N: int) -> dict:
    """The harmonic (k_1 .. k_T), |k_t| <= N, whose linearised operator at the trim,
    A0 + i lam A1 - lam^2 A2 (lam = k.Om), its rows scaled to unit norm, has the smallest
    s_min / s_max, and that ratio."""
    K = len(sig_trim)
    nw = len(gen.meta["exo_states"])
    sig, d1, d2 = ca.MX.sym("s", K), ca.MX.sym("d1", K), ca.MX.sym("d2", K)
    r = gen.casadi(f"{form}_residual")(sig, d1, d2, ca.DM.zeros(nw), ca.DM(mu))
    A = ca.Function("A", [sig, d1, d2], [ca.jacobian(r, sig), ca.jacobian(r, d1), ca.jacobian(r, d2)])
    A0, A1, A2 = (np.array(a) for a in A(sig_trim, np.zeros(K), np.zeros(K)))
    worst = (np.inf, None)
    for ks in itertools.product(range(-N, N + 1), repeat=len(omegas)):
        lam = float(np.dot(ks, omegas))
        op = A0 + 1j * lam * A1 - lam * lam * A2
        rows = np.linalg.norm(op, axis=1)  # each row to unit norm: at high harmonics the lam^2 rows would dominate
        s = np.linalg.svd(op / np.where(rows > 0, rows, 1.0)[:, None], compute_uv=False)
        ratio = float(s[-1] / s[0]) if s[0] > 0 else 0.0
        if ratio < worst[0]:
            worst = (ratio, list(ks))
    return {"s_min_relative": worst[0], "harmonics": worst[1]}


def solve_torus(
    gen: Generated,
    *,
    radii,
    mu: dict | None = None,
    bias: dict | None = None,
    formulation: str | None = None,
    tol: float = 1e-10,
    newton_tol: float = 1e-13,
    n_start: int | None = None,
    n_max: int | None = None,
    radius_step: float = 0.5,
    solver: str = "newton",
    anchor: str = "refuse",
) -> TorusSolution:
    """Quasi-periodic steady state on the torus of radii ``radii`` (one per tone, in the order the
    tones appear in the model's exo_states) with the biases at ``bias`` ({name: value}, 0 where not
    given), at the exosystem parameters ``mu``.

    ``solver`` "newton" (damped Newton on the square system) or "ipopt" (the rows as an NLP's
    equality constraints). The anchor "refuse" (a unique steady state), or "min-norm" for a plant with
    more inputs than outputs (its least-norm member: the min_norm formulation, square and regular).
    InputError for an exosystem that is not tones and biases or radii that do not fit it;
    NumericalError where Newton, the continuation or the harmonics' refinement does not converge,
    and for a resonant harmonic (metrics ``small_divisor``)."""
    t0 = time.perf_counter()
    gen.require_continuous("the torus collocation")
    if solver not in SOLVERS:
        raise OptionError("solver", solver, f"unknown solver (choose from {', '.join(SOLVERS)})")
    if check_anchor(anchor) != "refuse" and check_square(gen, formulation, anchor)["name"] != "min_norm":
        raise OptionError(
            "anchor",
            anchor,
            "the torus collocation solves unique steady states only (anchor refuse), and the least-norm member "
            "of a plant with more inputs than outputs (whose min_norm equations are regular)",
        )
    tones, biases = gen.tones, gen.biases
    names_w = gen.meta["exo_states"]
    radii = np.atleast_1d(np.asarray(radii, dtype=float))
    if radii.shape != (len(tones),) or not np.all(np.isfinite(radii) & (radii >= 0)):
        raise OptionError(
            "radius",
            "radius",
            f"{radii.tolist()}: needs one finite radius >= 0 per tone (0: that tone at rest; {len(tones)}: "
            + ", ".join(f"({names_w[i]}, {names_w[j]})" for i, j in tones)
            + ")",
        )
    bias = dict(bias or {})
    unknown = sorted(set(bias) - {names_w[b] for b in biases})
    if unknown:
        raise OptionError(
            "set", ", ".join(unknown), f"not a bias state of {gen.name} (biases: {[names_w[b] for b in biases]})"
        )
    ranges = gen.bias_ranges
    bias_values = np.array([float(bias.get(names_w[b], np.mean(r))) for b, r in zip(biases, ranges)])
    if not np.all(np.isfinite(bias_values)):
        raise OptionError("set", "bias", f"{bias_values.tolist()} is not finite")
    for b, v, (lo, hi) in zip(biases, bias_values, ranges):
        if not lo <= v <= hi:
            warnings.warn(
                f"{names_w[b]} = {v:g} is outside the range [{lo:g}, {hi:g}] that {gen.name} declares for it: "
                "computed anyway, but the model is not meant for it there",
                RangeWarning,
                stacklevel=2,
            )
    form = check_square(gen, formulation, anchor)["name"]
    mu_v = mu_vector(gen, mu)
    omegas = tone_frequencies(gen, mu_v)
    size = float(max(radii.max(), np.abs(bias_values).max(initial=0.0)))
    steps = max(1, math.ceil(size / radius_step))
    if steps > MAX_CONTINUATION_STEPS:
        raise OptionError(
            "radius", "radius", f"{radii.tolist()} is too large for the continuation in steps of {radius_step:g}"
        )
    names = gen.formulation(form)["sigma"]
    T = len(tones)
    n_start = (4 if T <= 2 else 2) if n_start is None else n_start
    n_max = (256 if T == 1 else 16) if n_max is None else n_max  # one tone: as the orbit collocation
    if not (isinstance(n_start, int) and isinstance(n_max, int) and 1 <= n_start and 2 * n_start <= n_max):
        raise OptionError("n_start", f"{n_start}, n_max {n_max}", "needs integers 1 <= n_start and 2 n_start <= n_max")
    if jacobian_entries(len(names), 4 * n_start + 1, T) > MAX_JACOBIAN:
        raise OptionError(
            "n_start",
            str(n_start),
            f"{T} tones of {len(names)} unknowns: the first refinement ({4 * n_start + 1} phases per tone) needs "
            f"a dense Jacobian of {jacobian_entries(len(names), 4 * n_start + 1, T):.2e} entries, above "
            f"{MAX_JACOBIAN:.0e}; start from fewer harmonics, or fewer tones",
        )
    at_trim = trim(gen, mu_v, form)
    sig_trim = np.array([at_trim[n] for n in names])
    divisor = small_divisor(gen, form, sig_trim, mu_v, omegas, n_max)
    where = f"torus collocation on radii {radii.tolist()} at mu = {mu_v.tolist()}"
    if divisor["s_min_relative"] <= SINGULAR_RTOL:
        raise NumericalError(
            f"{where}: resonant: the harmonic {divisor['harmonics']} of the frequencies {omegas.tolist()} "
            f"meets a transmission zero of the linearised plant (s_min / s_max = {divisor['s_min_relative']:.2e})"
        )

    def collocate(X0, M_, t):
        coll = _TorusCollocation(gen, form, M_, t * radii, t * bias_values, omegas, mu_v)
        return coll.solve(X0, newton_tol, solver)

    N = n_start
    M = 2 * N + 1
    X = np.broadcast_to(sig_trim.reshape(-1, *([1] * T)), (len(names), *([M] * T))).copy()
    newton_its = 0
    for i in range(1, steps + 1):
        try:
            X, its, res = collocate(X, M, i / steps)
        except NumericalError as exc:
            raise NumericalError(
                f"{where}: the continuation from the trim failed at {i} of {steps} steps ({exc})"
            ) from None
        newton_its += its
    history = []
    rng = np.random.default_rng(0)
    probe = 2 * np.pi * rng.random((256, T))  # off-grid phases where successive grids are compared
    while True:
        N2 = 2 * N
        M2 = 2 * N2 + 1
        if N2 > n_max or jacobian_entries(len(names), M2, T) > MAX_JACOBIAN:
            limit = f"n_max = {n_max}" if N2 > n_max else f"the dense Jacobian's limit, {MAX_JACOBIAN:.0e} entries"
            raise NumericalError(
                f"{where}: the harmonics did not converge by N = {N} per tone ({M**T} nodes, {limit}; last "
                f"change {history[-1][1]:.2e} relative to each unknown's size, tol {tol:g}); the steady state "
                f"needs more harmonics, or is nearly resonant (smallest divisor {divisor['s_min_relative']:.2e} "
                f"at harmonic {divisor['harmonics']})"
            )
        X0 = interpolate(X, omegas, grid_phases(M2, T))[0].T.reshape(len(names), *([M2] * T))
        X2, its, res = collocate(X0, M2, 1.0)
        newton_its += its
        change = relative_change(interpolate(X2, omegas, probe)[0], interpolate(X, omegas, probe)[0])
        history.append([N2, change])
        X, N, M = X2, N2, M2
        if change < tol:
            break
    sol = TorusSolution(
        gen=gen,
        formulation=form,
        arrays={"nodes": X, "radii": radii, "omegas": omegas, "mu": mu_v, "bias": bias_values},
        config={
            "method": "torus",
            "radii": radii.tolist(),
            "bias": dict(zip([names_w[b] for b in biases], bias_values.tolist())),
            "mu": dict(zip(gen.meta["exo_params"], mu_v.tolist())),
            "tol": tol,
            "newton_tol": newton_tol,
            "n_start": n_start,
            "n_max": n_max,
            "radius_step": radius_step,
            "solver": solver,
            "anchor": anchor,
        },
    )
    off = 2 * np.pi * rng.random((512, T))
    w_off = torus_w(tones, biases, len(names_w), radii, bias_values, off)
    mus = np.repeat(mu_v[None, :], len(off), axis=0)
    ss = steady_state(sol, w_off, mus)
    sol.metrics = {
        "harmonics": N,
        "nodes": M**T,
        "omegas": omegas.tolist(),
        "residual_nodes": float(res),
        "residual_offgrid": float(np.max(np.abs(residual(sol, w_off, mus)))),
        "convergence": history,
        "relative_change": history[-1][1],
        "small_divisor": divisor,
        "feasible": bool(np.all(ss["feasible"])),
        "input_ranges": {u: [float(np.min(ss[u])), float(np.max(ss[u]))] for u in gen.meta["inputs"]},
    }
    sol.stats = {"seconds": time.perf_counter() - t0, "newton_iterations": newton_its, "continuation_steps": steps}
    return sol
