"""The closed loop's feedforward along orbits: a batch whose row b follows its own circle |w| = r_b,
its (pi, c) computed once as Fourier series in the phase (w(t) is exogenous), from a Solution
(:func:`solution_orbit_feedforward`, within a tolerance of it) or from orbit Solutions
(:func:`stacked_orbit_feedforward`, their own series). Several tones (a torus, no one phase):
:class:`StageFeedforward` evaluates the Solution, or each row's own, at every RK4 stage of a
chunk of steps in one call."""

from __future__ import annotations

import copy

import numpy as np

from ..solution.feedforward import Feedforward, on_device
from ..solution.fourier import (
    fourier_basis,
    fourier_derivative,
    fourier_series,
    real_fourier_coefficients,
    truncate_harmonics,
)
from ..solution.protocol import Solution, apply_to_jet
from ..solution.steady import orbit_phase, orbit_w
from ..symbolic.generated import Generated


class StackedFourierFeedforward(Feedforward):
    """A row-aligned feedforward whose row b is a Fourier series in the phase theta of its own orbit
    (w = r (cos theta, -sin theta), :func:`cell_points`) of K values, with J terms in t = (e - mid) / half,
    e = |w| / radii[b] - 1 and (mid - half, mid + half) the row's ``band`` [B, 2]:
    values = sum_j t^j S_j(theta). ``groups``: (rows, coeffs [G, J, K, 2N + 1]) with one N per
    group; ``finish(values [n, K], w [n, nw], mu [n, nmu]) -> (pi, c)``. Points of rows in
    ``direct``, or outside the row's band (|t| > 1), are evaluated by ``direct_fn(w, mu) -> (pi, c)``
    instead. Without ``radii`` there is one term, in the phase alone.

    ``along(W [B, P, nw], mu [B, nmu])`` evaluates P points per row at once (simulate asks for a
    chunk of RK4 stages); ``__call__(w, mu)`` one point per row."""

    row_aligned = True  # row b is orbit b: simulate() must call it on the whole batch

    def __init__(self, groups, K: int, finish, *, radii=None, band=None, direct=(), direct_fn=None):
        import torch

        self.groups = [
            (
                torch.as_tensor(np.asarray(rows, dtype=np.int64)),
                torch.as_tensor(np.asarray(C, dtype=float)).flatten(1, 2).transpose(1, 2).contiguous(),
                np.shape(C)[1],
                (np.shape(C)[-1] - 1) // 2,
            )
            for rows, C in groups
            if len(rows)
        ]
        self.K = K
        self.radii = None if radii is None else torch.as_tensor(np.asarray(radii, dtype=float))
        self.mid = self.half = None
        if radii is not None:
            band = torch.as_tensor(np.asarray(band, dtype=float)).reshape(-1, 2)
            self.mid, self.half = band.mean(1)[:, None], (band[:, 1:] - band[:, :1]) / 2
        self.finish = finish
        self.direct = torch.as_tensor(np.asarray(direct, dtype=np.int64))
        self.direct_fn = direct_fn

    def along(self, W, mu):
        """(pi [B, P, nx], c [B, P, nu]) at P points per row, W [B, P, nw]: each row's series; a
        point outside its row's band, or a row without a series, from the Solution itself."""
        import torch

        B, P = W.shape[:2]
        th = orbit_phase(W)  # [B, P]
        vals = torch.zeros(B, P, self.K, dtype=torch.float64, device=W.device)
        t = (
            None
            if self.radii is None
            else (torch.linalg.vector_norm(W, dim=-1) / self.radii[:, None] - 1 - self.mid) / self.half
        )  # [B, P]
        for rows, CT, J, _ in self.groups:  # the series' N is CT's
            V = fourier_series(th[rows], CT).unflatten(-1, (J, self.K))  # [G, P, J, K]
            v = V[:, :, J - 1]
            for j in range(J - 2, -1, -1):  # Horner in t
                assert t is not None  # J > 1: a quadratic in e, which only a band (radii) gives
                v = V[:, :, j] + t[rows][..., None] * v
            vals[rows] = v
        flat = lambda a: a.reshape(B * P, a.shape[-1])  # noqa: E731
        mus = mu[:, None, :].expand(B, P, mu.shape[-1])
        pi, c = self.finish(flat(vals), flat(W), flat(mus))
        bad = torch.zeros(B, P, dtype=torch.bool, device=W.device)
        bad[self.direct] = True
        if t is not None:
            bad |= ~(t.abs() <= 1)
        bad = bad.reshape(-1)
        if bad.any():
            assert self.direct_fn is not None  # rows are evaluated directly only when it is given
            pi, c = pi.clone(), c.clone()
            pi[bad], c[bad] = self.direct_fn(flat(W)[bad], flat(mus)[bad])
        return pi.reshape(B, P, -1), c.reshape(B, P, -1)

    def __call__(self, w, mu):
        pi, c = self.along(w[:, None, :], mu)
        return pi[:, 0], c[:, 0]

    def to(self, device) -> StackedFourierFeedforward:
        """A copy whose tensors are on ``device``; its direct points are evaluated on the CPU
        (the Solution's) and moved (:func:`regsym.solution.feedforward.on_device`)."""
        out = copy.copy(self)
        out.groups = [(rows.to(device), CT.to(device), J, N) for rows, CT, J, N in self.groups]
        for name in ("radii", "mid", "half", "direct"):
            if getattr(self, name) is not None:
                setattr(out, name, getattr(self, name).to(device))
        if self.direct_fn is not None:
            out.direct_fn = on_device(self.direct_fn, device)
        return out


class StageFeedforward(Feedforward):
    """A row-aligned feedforward of Solutions evaluated directly at the RK4 stages of a chunk of
    steps, in one call (:func:`regsym.closed_loop.simulate.simulate` asks ``along`` for them; w(t)
    is exogenous): ``solutions`` is one Solution for every row, or a list of one per row (a
    reference grid's torus Solutions). Exact, not an interpolant: what several tones use, whose
    w(t) fills a torus rather than a circle."""

    row_aligned = True

    def __init__(self, solutions, device=None):
        self.solutions = solutions if isinstance(solutions, list) else None
        self.solution = None if isinstance(solutions, list) else solutions
        first = self.solution if self.solution is not None else solutions[0]
        self.rec = first.gen.reconstruct_fn(first.formulation)
        self.device = device  # None: the CPU's tensors; else evaluated on the CPU, moved there

    def along(self, W, mu):
        """(pi [B, P, nx], c [B, P, nu]) at W [B, P, nw]: the Solution(s) at every point."""
        import torch

        W, mu = W.cpu(), mu.cpu()
        B, P, nw = W.shape
        mus = mu[:, None, :].expand(B, P, mu.shape[-1])
        if self.solution is not None:
            pi, c = apply_to_jet(self.solution, self.rec, W.reshape(B * P, nw), mus.reshape(B * P, -1))
            pi, c = pi.reshape(B, P, -1), c.reshape(B, P, -1)
        else:
            assert self.solutions is not None and len(self.solutions) == B  # one Solution per row
            rows = [apply_to_jet(s, self.rec, W[b], mus[b]) for b, s in enumerate(self.solutions)]
            pi, c = torch.stack([p for p, _ in rows]), torch.stack([c for _, c in rows])
        return (pi, c) if self.device is None else (pi.to(self.device), c.to(self.device))

    def __call__(self, w, mu):
        pi, c = self.along(w[:, None, :], mu)
        return pi[:, 0], c[:, 0]

    def to(self, device) -> StageFeedforward:
        """On another device: the Solutions evaluated on the CPU and their values moved."""
        import torch

        out = copy.copy(self)
        out.device = None if torch.device(device).type == "cpu" else torch.device(device)
        return out


def stacked_orbit_feedforward(gen: Generated, orbits: list) -> StackedFourierFeedforward:
    """Feedforward for a batch whose row b follows its own orbit Solution: the jet's Fourier
    series (sigma and its two Lie derivatives: Omega^d times the d-th phase derivative) evaluated
    at the phase of w, padded to the largest degree, then the generated reconstruction."""
    nmax = max((o.arrays["nodes"].shape[1] - 1) // 2 for o in orbits)
    C = []
    for o in orbits:
        A = truncate_harmonics(real_fourier_coefficients(o.arrays["nodes"]), nmax)
        om = float(o.arrays["omega"])
        C.append(np.concatenate([A, om * fourier_derivative(A, 1), om**2 * fourier_derivative(A, 2)])[None])
    k = orbits[0].arrays["nodes"].shape[0]
    rec = gen.reconstruct_fn(orbits[0].formulation)
    return StackedFourierFeedforward(
        [(np.arange(len(orbits)), np.stack(C))],
        3 * k,
        lambda v, w, mu: rec(v[:, :k], v[:, k : 2 * k], v[:, 2 * k :], w, mu),
    )


FOURIER_TOL = 1e-12  # the interpolation error the grid's Fourier feedforward must reach
# ... of a PINN's refined steady state: each circle is refined on its own, and its inputs carry the
# nodes' round-off times (k omega)^2 (about 1e-12), so the circles between disagree by that much
REFINED_TOL = 1e-11


FOURIER_HARMONICS = (24, 48, 96, 192, 384)


def _check_error(E, S, N: int, n: int, t_check, ref) -> float:
    """The largest relative error ``|v - ref| / max(1, |ref|)`` of the series S [3 terms, K, 2N+1]
    cut to n harmonics, evaluated by the basis E [M, 2N+1] on the circles t_check [2], against ref
    [2 circles, M, K]."""
    cols = np.r_[0 : n + 1, N + 1 : N + 1 + n]
    V = E[:, cols] @ S[:, :, cols].transpose(0, 2, 1)  # [3 terms, M, K]
    e = t_check[:, None, None]
    with np.errstate(all="ignore"):
        v = V[0] + e * (V[1] + e * V[2])  # [2 circles, M, K]
        return float(np.max(np.abs(v - ref) / np.maximum(1.0, np.abs(ref))))


def solution_orbit_feedforward(
    sol: Solution, radii, mu, band, *, tol: float = FOURIER_TOL, harmonics=FOURIER_HARMONICS
) -> tuple[StackedFourierFeedforward, dict]:
    """The Solution's feedforward (pi, c) near each row's orbit |w| = radii[b] at mu[b], computed
    once (w(t) is exogenous). ``band`` [B, 2]: the range (lo, hi) of e = |w| / radii[b] - 1 the
    row's points will take (:func:`stage_band`; a band about 0 is first widened to (-h, h), h =
    max(-lo, hi), so that its middle circle is the orbit itself). The Solution on the three circles e = lo, mid, hi
    at 2N + 1 phases is turned into Fourier series in the phase and a quadratic in e (in
    t = (e - mid) / half, -1..1). N is the
    first of ``harmonics`` whose interpolant is within 3/4 tol of the Solution at the 2N + 1 phases
    halfway between, on the two circles halfway between (``|v - ref| / max(1, |ref|)`` over every
    state and input); the series is then cut to the fewest harmonics (of N/8, 2N/8, ..) that stay
    within 3/4 tol there. A row that no N reaches, and a point outside its band, is evaluated by
    the Solution itself. Returns the feedforward (row-aligned, for simulate) and {"kind", "tol",
    "harmonics" (min, median and max over the rows), "max_interpolation_error", "rows_direct"}."""
    radii = np.asarray(radii, dtype=float)
    mu = np.atleast_2d(np.asarray(mu, dtype=float))
    band = np.asarray(band, dtype=float).reshape(-1, 2)
    B, meta = len(radii), sol.gen.meta
    nx, K = len(meta["states"]), len(meta["states"]) + len(meta["inputs"])
    rec = sol.gen.reconstruct_fn(sol.formulation)
    # a band about the circle itself is widened to be centred on it, so that the middle ring is the
    # run's own orbit (a PINN's refined values and orbit checks there are those its validity computed)
    reach = np.abs(band).max(1, keepdims=True)
    band = np.where((band[:, :1] < 0) & (band[:, 1:] > 0), np.hstack([-reach, reach]), band)
    mid, half = band.mean(1)[:, None], (band[:, 1:] - band[:, :1]) / 2
    t_ring, t_check = np.array([-1.0, 0.0, 1.0]), np.array([-0.5, 0.5])
    rings, checks = mid + half * t_ring, mid + half * t_check  # e: [B, 3], [B, 2]
    L = np.linalg.inv(np.vander(t_ring, 3, increasing=True))  # ring values -> S0, S1, S2

    def values(th, e, rows):
        """The Solution at phases th [P] on the circles radii (1 + e[rows]) [rows, R]: [rows, R, P, K]."""
        r = radii[rows][:, None, None] * (1 + e[rows])[:, :, None]
        w = orbit_w(r, th).reshape(-1, 2)
        m = np.repeat(mu[rows], e.shape[1] * len(th), axis=0)
        with np.errstate(all="ignore"):
            pi, c = apply_to_jet(sol, rec, w, m)
        return np.concatenate([pi.numpy(), c.numpy()], axis=1).reshape(len(rows), e.shape[1], len(th), K)

    coeffs: dict[int, np.ndarray] = {}  # row -> its series, for the rows an N reaches
    order, errs = np.zeros(B, dtype=int), np.full(B, np.nan)
    todo = list(range(B))
    for N in harmonics:
        if not todo:
            break
        M = 2 * N + 1
        th = 2 * np.pi * np.arange(M) / M
        X, ref = values(th, rings, todo), values(th + np.pi / M, checks, todo)  # [rows, 3 | 2, M, K]
        E = fourier_basis(th + np.pi / M, N).numpy()  # [M, 2N+1]
        left = []
        for j, b in enumerate(todo):
            A = np.stack([real_fourier_coefficients(X[j, i].T) for i in range(3)])  # [3 rings, K, 2N+1]
            S = np.tensordot(L, A, axes=1)  # v = S0 + t S1 + t^2 S2
            err = _check_error(E, S, N, N, t_check, ref[j])
            if not (np.isfinite(err) and err < 0.75 * tol):
                left.append(b)
                continue
            for n in sorted({max(1, (N * k) // 8) for k in range(1, 8)}):
                e_n = _check_error(E, S, N, n, t_check, ref[j])
                if e_n < 0.75 * tol:
                    N_b, err = n, e_n
                    break
            else:
                N_b = N
            coeffs[b], order[b], errs[b] = truncate_harmonics(S, N_b), N_b, err
        todo = left
    done = [b for b in range(B) if b in coeffs]
    groups = [
        (np.array(rows), np.stack([coeffs[b] for b in rows]))
        for n in sorted(set(order[done].tolist()))
        for rows in [[b for b in done if order[b] == n]]
    ]
    ff = StackedFourierFeedforward(
        groups,
        K,
        lambda v, w, m: (v[:, :nx], v[:, nx:]),
        radii=radii,
        band=band,
        direct=todo,
        direct_fn=lambda w, m: apply_to_jet(sol, rec, w, m),
    )
    n_done = order[done]
    return ff, {
        "kind": "fourier",
        "tol": tol,
        "harmonics": [int(n_done.min()), int(np.median(n_done)), int(n_done.max())] if done else None,
        "max_interpolation_error": float(np.nanmax(errs)) if done else None,
        "rows_direct": len(todo),
    }


def orbit_feedforward(sol: Solution, w0, mu, T: float, dt: float) -> tuple[StackedFourierFeedforward, dict]:
    """:func:`solution_orbit_feedforward` for runs from w0 [B, nw] at mu [B, nmu] over T with RK4
    step dt: each row on its circle |w| = |w0|, over the band its RK4 stages take (:func:`stage_band`),
    within FOURIER_TOL (a PINN's refined steady state: REFINED_TOL)."""
    w0 = np.atleast_2d(np.asarray(w0, dtype=float))
    mu = np.atleast_2d(np.asarray(mu, dtype=float))
    from .simulate import check_horizon

    band = stage_band(sol.gen, w0, mu, dt, check_horizon(T, dt))
    tol = REFINED_TOL if getattr(sol, "output", None) == "refined" else FOURIER_TOL
    return solution_orbit_feedforward(sol, np.hypot(w0[:, 0], w0[:, 1]), mu, band, tol=tol)


def stage_band(gen: Generated, w0, mu, dt: float, steps: int) -> np.ndarray:
    """[B, 2]: the range of e = |w| / |w(0)| - 1 that the exosystem's RK4 (simulate's) takes each
    row's w to over ``steps`` steps: the four stages' offsets from one step, plus the radius' drift
    per step times ``steps``, widened by a tenth of the width and 1e-12."""
    import torch

    from .simulate import exo_stages

    w, m = torch.as_tensor(np.asarray(w0, dtype=float)), torch.as_tensor(np.asarray(mu, dtype=float))
    W, _, end = exo_stages(gen, w, m, dt, 1)
    r = torch.linalg.vector_norm(w, dim=-1)
    e = (torch.linalg.vector_norm(W, dim=-1) / r[:, None] - 1).numpy()  # [B, 4]
    drift = ((torch.linalg.vector_norm(end, dim=-1) / r - 1) * steps).numpy()
    lo = np.minimum(0, drift) + e.min(1)
    hi = np.maximum(0, drift) + e.max(1)
    pad = 0.1 * (hi - lo) + 1e-12
    return np.stack([lo - pad, hi + pad], 1)
