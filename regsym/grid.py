"""The paper's grid experiment: w1(0) x Omega cells, each a 30 s closed-loop run.

Numerics only: returns the cells and a summary; the CLI writes them. The default axes come
from the model (its ``exo_radius`` and ``exo_params`` range, :func:`default_axes`), within the
Solution's region; each cell records every error of the model by name (:func:`error_names`) and
the summary one of them (:func:`headline_error`). With ``invalid="refuse"`` a cell to simulate
where the Solution is not valid is an InputError (:func:`validity_problem` says why); with
``invalid="skip"`` (the CLI's default) such cells are not simulated, and say why.

A cell (w1(0), Omega) follows the exosystem orbit that starts at (w1(0), 0): the circle
|w| = w1(0) at mu = Omega. Where the Solution carries an error estimate (a PINN's error map, a
Taylor series' truncation estimate), each cell records the largest estimate on that circle
(``error_estimate``; empty where unknown) and whether the Solution is valid on all of it
(``valid``); the summary counts the cells outside the validated region.
"""

from __future__ import annotations

import copy
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from .baseline.orbit import solve_orbit
from .errors import InputError, NumericalError, OptionError
from .feedforward import Feedforward, feedforward_on, on_device
from .fourier import fourier_basis, fourier_derivative, fourier_series, real_fourier_coefficients, truncate_harmonics
from .generated import Generated
from .grid_config import Axis, GridConfig, Lqr, OmegaAxis, Sim, Stabilizer, W1Axis
from .paper_pd import stabilizer_controller
from .sim import lqr_gain, simulate, solution_feedforward
from .solution import Solution, apply_to_jet, steady_state
from .steady import orbit_phase, orbit_w

if TYPE_CHECKING:
    import torch

W1_CELLS, OMEGA_CELLS = 24, 11  # default axis lengths (the helicopter's 264 cells)


def default_axes(gen: Generated, sol: Solution | None = None) -> dict[str, Axis]:
    """The grid's default axes for a model, {"w1": W1Axis, "Omega": OmegaAxis}: w1(0) = R/24 .. R
    (24 values) with R the model's ``exo_radius``, and Omega over the range its ``exo_params``
    declare (11 values); both within the region of ``sol`` where one is given (its radius, its
    single mu or its mu range; an orbit Solution gives its one circle). For the helicopter these
    are the paper's 264 cells (GridConfig's default axes)."""
    meta = gen.meta
    if list(meta["exo_params"]) != ["Omega"]:
        raise InputError(
            gen.folder,
            "exo_params",
            "the grid needs exactly one exosystem parameter, named Omega "
            f"(this model has {', '.join(meta['exo_params']) or 'none'})",
        )
    lo, hi = (float(v) for v in meta["exo_param_ranges"]["Omega"])
    R = meta.get("exo_radius")
    orbit_r = None
    if sol is not None:
        reg = sol.region()
        if reg.radius is not None:
            if reg.on_orbit:
                orbit_r = reg.radius
            R = reg.radius if R is None else min(float(R), reg.radius)
        if reg.single_mu:
            lo = hi = float(reg.mu_lo[0])
        else:
            lo, hi = max(lo, float(reg.mu_lo[0])), min(hi, float(reg.mu_hi[0]))
        if hi < lo:
            raise InputError(
                gen.folder,
                "exo_params",
                f"the {sol.kind} Solution's Omega range [{float(reg.mu_lo[0]):g}, {float(reg.mu_hi[0]):g}] "
                f"lies outside the range {gen.name} declares: no default Omega axis; give the grid config's [Omega]",
            )
    where = f"the default grid axes of {gen.name}" + (f" within the {sol.kind} Solution's region" if sol else "")
    if orbit_r is not None:
        w1 = W1Axis.from_mapping({"start": orbit_r, "stop": orbit_r, "step": orbit_r}, where)
    elif R is None:
        raise InputError(gen.folder, "exo_radius", "the model declares none: give the grid config's [w1] axis")
    else:
        R = float(R)
        w1 = W1Axis.from_mapping({"start": R / W1_CELLS, "stop": R, "step": R / W1_CELLS}, where)
    step = (hi - lo) / (OMEGA_CELLS - 1) if hi > lo else 1.0
    om = OmegaAxis.from_mapping({"start": lo, "stop": hi, "step": step}, where)
    return {"w1": w1, "Omega": om}


def error_names(meta: dict) -> list[str]:
    """The names of a model's errors (rows of h): its ``error_names``, else e1..ep."""
    return list(meta.get("error_names") or [f"e{k + 1}" for k in range(int(meta["errors"]))])


def headline_error(meta: dict) -> str:
    """The error a grid summarises: the one the model's reference figures are about, else the
    model's only error, else ``worst`` (per run, the largest of the errors' mean |e|)."""
    fig = meta.get("reference_figures")
    if fig:
        return fig["error"]
    names = error_names(meta)
    return names[0] if len(names) == 1 else "worst"


def run_validity_problem(sol: Solution, w0, mu) -> str | None:
    """Why ``sol`` is not valid for a run from ``w0`` at ``mu``, or None where it is: a harmonic
    exosystem's run follows the circle |w| = |w0| (:func:`validity_problem`), any other is judged
    at w0 itself."""
    if len(w0) == 2:
        return validity_problem(sol, math.hypot(*w0), np.array(mu))
    w, m = np.array([w0], dtype=float), np.array([mu], dtype=float)
    return None if bool(sol.valid(w, m)[0]) else (sol.invalid_reason(w, m)[0] or "not valid there")


def validity_problem(sol: Solution, radius: float, mu, n: int = 64) -> str | None:
    """Why ``sol`` is not valid on the orbit |w| = radius at ``mu`` (its first invalid point), or
    None where it is valid on all of it: the radius or mu outside its region, or its error
    estimate above tol or unknown."""
    mu = np.atleast_1d(np.asarray(mu, dtype=float))
    w, m = cell_points(radius, mu, n)
    with np.errstate(all="ignore"):
        ok = np.asarray(sol.valid(w, m), dtype=bool)
    if ok.all():
        return None
    i = int(np.argmin(ok))
    why = sol.invalid_reason(w[i : i + 1], m[i : i + 1])[0] or f"not valid there ({sol.describe_validity()})"
    if bool(sol.in_domain(w[i : i + 1], m[i : i + 1])[0]):
        return why
    reg, names, detail = sol.region(), sol.gen.meta["exo_params"], []
    R = reg.radius
    if R is not None:
        if reg.on_orbit and abs(radius - R) > 1e-9 * max(1.0, R):
            detail.append(f"|w| = {radius:g} is not the orbit's radius {R:g}")
        elif not reg.on_orbit and radius > R * (1 + 1e-12):
            detail.append(f"|w| = {radius:g} is beyond the radius {R:g} it is valid for")
    if reg.single_mu:
        ref = reg.mu_lo
        for k, nm in enumerate(names):
            if abs(mu[k] - ref[k]) > 1e-12 * (1 + abs(ref[k])):
                detail.append(f"{nm} = {mu[k]:g} is not the Solution's {nm} = {ref[k]:g}")
    else:
        lo, hi = reg.mu_lo, reg.mu_hi
        for k, nm in enumerate(names):
            if not lo[k] - 1e-12 <= mu[k] <= hi[k] + 1e-12:
                detail.append(f"{nm} = {mu[k]:g} is outside the trained range [{lo[k]:g}, {hi[k]:g}]")
    return (", ".join(detail) + f" (its region: {sol.describe_validity()})") if detail else why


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
        (the Solution's) and moved (:func:`regsym.feedforward.on_device`)."""
        out = copy.copy(self)
        out.groups = [(rows.to(device), CT.to(device), J, N) for rows, CT, J, N in self.groups]
        for name in ("radii", "mid", "half", "direct"):
            if getattr(self, name) is not None:
                setattr(out, name, getattr(self, name).to(device))
        if self.direct_fn is not None:
            out.direct_fn = on_device(self.direct_fn, device)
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
    row's points will take (:func:`stage_band`). The Solution on the three circles e = lo, mid, hi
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
    step dt: each row on its circle |w| = |w0|, over the band its RK4 stages take (:func:`stage_band`)."""
    w0 = np.atleast_2d(np.asarray(w0, dtype=float))
    mu = np.atleast_2d(np.asarray(mu, dtype=float))
    from .sim import check_horizon

    band = stage_band(sol.gen, w0, mu, dt, check_horizon(T, dt))
    return solution_orbit_feedforward(sol, np.hypot(w0[:, 0], w0[:, 1]), mu, band)


def stage_band(gen: Generated, w0, mu, dt: float, steps: int) -> np.ndarray:
    """[B, 2]: the range of e = |w| / |w(0)| - 1 that the exosystem's RK4 (simulate's) takes each
    row's w to over ``steps`` steps: the four stages' offsets from one step, plus the radius' drift
    per step times ``steps``, widened by a tenth of the width and 1e-12."""
    import torch

    from .sim import exo_stages

    w, m = torch.as_tensor(np.asarray(w0, dtype=float)), torch.as_tensor(np.asarray(mu, dtype=float))
    W, _, end = exo_stages(gen, w, m, dt, 1)
    r = torch.linalg.vector_norm(w, dim=-1)
    e = (torch.linalg.vector_norm(W, dim=-1) / r[:, None] - 1).numpy()  # [B, 4]
    drift = ((torch.linalg.vector_norm(end, dim=-1) / r - 1) * steps).numpy()
    lo = np.minimum(0, drift) + e.min(1)
    hi = np.maximum(0, drift) + e.max(1)
    pad = 0.1 * (hi - lo) + 1e-12
    return np.stack([lo - pad, hi + pad], 1)


def cell_points(radius: float, mu: np.ndarray, n: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(w [n, 2], mu [n, nmu]): n points on the orbit of a cell, the circle |w| = radius."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    w = orbit_w(radius, th)
    return w, np.repeat(np.atleast_2d(np.asarray(mu, dtype=float)), n, 0)


def orbit_feasible(sol: Solution, radius: float, mu: np.ndarray, n: int = 64) -> bool:
    """Whether the steady state is feasible (inputs within bounds) at n points of the orbit
    |w| = radius at mu."""
    w, m = cell_points(radius, mu, n)
    with np.errstate(all="ignore"):
        ss = steady_state(sol, w, m)
    return bool(np.all(ss["feasible"]))


def cell_error_estimate(sol: Solution, radius: float, mu: np.ndarray, n: int = 64) -> dict:
    """{"error_estimate": max of the Solution's estimate over the cell's orbit (None where the
    Solution has none, or it is unknown at some point), "valid": the Solution is valid on all of
    it, "estimated": whether the Solution carries an estimate at all}."""
    w, m = cell_points(radius, mu, n)
    with np.errstate(all="ignore"):
        est = sol.error_estimate(w, m)
        valid = bool(np.all(sol.valid(w, m)))
    if est is None:
        return {"error_estimate": None, "valid": valid, "estimated": False}
    est = np.asarray(est, dtype=float)
    value = float(est.max()) if est.size and np.all(np.isfinite(est)) else None
    return {"error_estimate": value, "valid": valid, "estimated": True}


def validated_region_summary(cells: list[dict], tol: float | None) -> dict:
    """How many cells lie outside the validated region: the estimate above ``tol`` or unknown."""
    est = [c for c in cells if c.get("error_estimate") is not None]
    above = [c for c in est if tol is not None and c["error_estimate"] > tol]
    unknown = len(cells) - len(est)
    return {
        "tol": tol,
        "cells": len(cells),
        "with_estimate": len(est),
        "above_tol": len(above),
        "unknown": unknown,
        "outside_validated": len(above) + unknown,
        "not_valid": sum(1 for c in cells if c.get("valid") is False),
        "worst": max((c["error_estimate"] for c in est), default=None),
    }


INVALID = ("ignore", "refuse", "warn", "skip")


def _check_cells_valid(sol, cells, feasible, estimates, invalid: str, where: str) -> dict[int, str]:
    """Refuse (InputError), warn (RangeWarning) about, or skip (a RangeWarning; the returned {cell
    index: why}, not to be simulated) the feasible cells where ``sol`` is not valid."""
    import warnings

    from .errors import RangeWarning

    bad = [i for i in range(len(cells)) if feasible[i] and estimates[i] is not None and not estimates[i]["valid"]]
    if not bad:
        return {}
    a, om = cells[bad[0]]
    why = validity_problem(sol, float(a), np.array([om])) or "not valid there"
    cell = f"cell (w1(0), Omega) = ({a:g}, {om:g})"
    count = f"{len(bad)} of the {int(np.sum(feasible))} cells to simulate are outside the Solution's validity"
    if invalid == "skip":
        warnings.warn(
            f"{where}: {count}: not simulated (valid: false, with the reason in each cell); the first, {cell}: {why}",
            RangeWarning,
            stacklevel=3,
        )
        return {i: validity_problem(sol, float(cells[i][0]), np.array([cells[i][1]])) or "not valid there" for i in bad}
    if invalid == "refuse":
        raise InputError(
            where,
            cell,
            f'{why}; {count} (invalid = "warn" simulates them anyway; or give axes within it in the grid config)',
            remedy={"invalid": "warn"},
        )
    warnings.warn(
        f"{where}: {count}, simulated anyway and marked valid: false; the first, {cell}: {why}",
        RangeWarning,
        stacklevel=3,
    )
    return {}


def simulate_in_grid_loop(gen: Generated, ff, w0, mu, sim: Sim, lqr: Lqr, stabilizer: Stabilizer, **options):
    """:func:`regsym.sim.simulate` of runs from w0 at mu with the feedforward ``ff`` in a grid's
    loop: its LQR weights and stabilizer, horizon, RK4 step and state bound (the sections of its
    GridConfig); ``options`` go to simulate (e.g. record_every). What the report's traces and
    the bounded cells run, so that they are the loop the grid's cells ran."""
    L = lqr_gain(gen, q=lqr.q, r=lqr.r)
    return simulate(
        gen,
        ff,
        L.K,
        w0,
        mu,
        T=sim.T,
        dt=sim.dt,
        state_bound=sim.state_bound,
        controller=stabilizer_controller(stabilizer.kind, gen, ff),
        **options,
    )


def run_grid(
    gen: Generated,
    sol: Solution | None,
    cfg: GridConfig,
    *,
    reference: str | None = None,
    training_points=None,
    progress=None,
    invalid: str = "ignore",
    where: str = "solution",
    feedforward: str = "fourier",
    device: str | torch.device = "cpu",
) -> dict:
    """Simulate every feasible cell; reference='orbit' uses an orbit collocation per cell instead of sol.

    ``cfg``: the grid config; each of its sections goes to the function that reads it (the axes
    give the cells, ``sim`` the runs, ``lqr`` the gain, ``stabilizer`` the controller,
    ``estimator`` :func:`regsym.grid_estimated.simulate_cells` where it is enabled).

    ``feedforward``: "fourier" computes the Solution's (pi, c) once per cell along its orbit (w(t)
    is exogenous; :func:`solution_orbit_feedforward`), "per-stage" evaluates the Solution at every
    RK4 stage and the plant in torch (the earlier path: the same errors to about 1e-13, many times
    slower; kept as the check of the first, which evaluates the plant through its generated C).

    ``invalid`` says what to do with cells to simulate where ``sol`` is not valid (outside its
    region, or its error estimate above tol or unknown): "ignore", "refuse" (InputError naming
    ``where`` (the Solution's folder), the first such cell and why, before any simulation), "warn"
    (a RangeWarning, then simulated) or "skip" (a RangeWarning; not simulated, each with its
    reason, and counted in the summary's ``not_simulated_invalid``). They are recorded ``valid:
    false`` in every case.

    ``device``: where the closed loop's tensors live (regsym.device); the estimator's grid runs on
    the CPU only. ``progress(event)``, when given, is told of each cell's feasibility, the
    feedforward's start and end and the simulation's steps ({"phase", unit: done, "of"})."""
    import torch

    device = torch.device(device)
    if cfg.estimator.enabled and device.type != "cpu":
        raise OptionError("device", str(device), "the grid's [estimator] section runs on the CPU only")
    t0 = time.perf_counter()
    w1s, oms = cfg.w1.values(), cfg.Omega.values()
    cells = [(a, b) for b in oms for a in w1s]
    feasible = np.zeros(len(cells), dtype=bool)
    groups = []
    estimates: list[dict | None] = [None] * len(cells)
    for i, (a, om) in enumerate(cells):
        if reference is None:  # the Solution's own estimate; an orbit reference has none
            assert sol is not None  # only an orbit reference runs without a Solution
            estimates[i] = cell_error_estimate(sol, float(a), np.array([om]))
        if reference == "orbit":
            try:
                orb = solve_orbit(gen, radius=float(a), mu={"Omega": float(om)})
                feasible[i] = bool(orb.metrics["feasible"])
                if feasible[i]:
                    groups.append((np.array([i]), orb))
            except NumericalError:
                feasible[i] = False
        else:
            assert sol is not None
            feasible[i] = orbit_feasible(sol, float(a), np.array([om]))
        if progress is not None:
            progress({"phase": "feasibility", "cell": i + 1, "of": len(cells)})
    t_feas = time.perf_counter() - t0
    if invalid not in INVALID:
        raise OptionError("invalid", invalid, f"choose from {', '.join(INVALID)}")
    skipped: dict[int, str] = {}
    if reference is None and invalid != "ignore":
        skipped = _check_cells_valid(sol, cells, feasible, estimates, invalid, where)
    simulated = feasible.copy()
    simulated[list(skipped)] = False
    idx = np.nonzero(simulated)[0]
    L = lqr_gain(gen, q=cfg.lqr.q, r=cfg.lqr.r)
    w0 = np.array([[cells[i][0], 0.0] for i in idx])
    mu = np.array([[cells[i][1]] for i in idx])
    t_ff = time.perf_counter()
    if progress is not None:
        progress({"phase": "feedforward", "cell": 0, "of": len(idx)})
    ff_info = {"kind": "orbit"}
    est_on = cfg.estimator.enabled
    if est_on and reference is None:
        feedforward = "per-stage"  # the estimate leaves the cells' orbits: the Solution at every stage
    if reference == "orbit":
        ff = stacked_orbit_feedforward(gen, [orb for _, orb in groups])  # row k <-> feasible cell k
    elif feedforward == "fourier":
        assert sol is not None
        ff, ff_info = orbit_feedforward(
            sol, w0.reshape(-1, 2), mu.reshape(-1, 1), cfg.sim.T, cfg.sim.dt
        )  # row k <-> feasible cell k
    elif feedforward == "per-stage":
        assert sol is not None
        ff, ff_info = solution_feedforward(sol), {"kind": "per-stage"}
    else:
        raise InputError("feedforward", feedforward, "choose fourier or per-stage")
    ff = feedforward_on(ff, device)
    ctl = stabilizer_controller(cfg.stabilizer.kind, gen, ff)
    if progress is not None:
        progress({"phase": "feedforward", "cell": len(idx), "of": len(idx)})
    t1 = time.perf_counter()
    names = error_names(gen.meta)
    head = headline_error(gen.meta)
    if est_on:  # Omega unknown: the estimator's closed loop (regsym.grid_estimated)
        from .grid_estimated import COLUMNS, simulate_cells

        res, est_rows, est_summary = (
            simulate_cells(
                gen,
                sol,
                cfg.sim,
                cfg.estimator,
                L.K,
                w0,
                mu,
                ff,
                ctl,
                reference=reference,
                where=where,
                headline=names.index(head) if head in names else None,
                progress=progress,
            )
            if len(idx)
            else (None, [], {})
        )
    else:
        res = (
            simulate(
                gen,
                ff,
                L.K,
                w0,
                mu,
                T=cfg.sim.T,
                dt=cfg.sim.dt,
                state_bound=cfg.sim.state_bound,
                controller=ctl,
                plant="torch" if feedforward == "per-stage" else "c",
                device=device,
                progress=progress,
            )
            if len(idx)
            else None
        )
    t_sim = time.perf_counter() - t1
    col = f"mean_abs_{head}"
    out_cells = []
    k_of = {int(i): k for k, i in enumerate(idx)}
    train = {(round(a, 6), round(b, 6)) for a, b in (training_points or [])}
    others = [n for n in names if n != head]
    for i, (a, om) in enumerate(cells):
        row = {
            "w1": float(a),
            "Omega": float(om),
            "feasible": bool(feasible[i]),
            "diverged": False,
            col: None,
            f"max_abs_{head}": None,
            "t_end": None,
            "reason": "",
            "training": (round(float(a), 6), round(float(om), 6)) in train,
        }
        if est_on:
            row.update(dict.fromkeys(COLUMNS))
        for n in others:
            row[f"mean_abs_{n}"] = row[f"max_abs_{n}"] = None
        if simulated[i]:
            assert res is not None  # a simulated cell has a result
            k = k_of[i]
            row["diverged"] = bool(res.diverged[k])
            row["t_end"] = float(res.t_end[k])
            row["reason"] = res.reason[k]
            if est_on:
                row.update(est_rows[k])
            if not res.diverged[k]:
                for j, n in enumerate(names):
                    row[f"mean_abs_{n}"] = float(res.mean_abs_error[k, j])
                    row[f"max_abs_{n}"] = float(res.max_abs_error[k, j])
                if head == "worst":
                    row[col] = float(res.mean_abs_error[k].max())
                    row["max_abs_worst"] = float(res.max_abs_error[k].max())
        elif i in skipped:
            row["reason"] = f"not simulated: the Solution is not valid here ({skipped[i]})"
        else:
            row["reason"] = "no feasible steady state on this orbit"
        est = estimates[i]
        row["error_estimate"] = est["error_estimate"] if est is not None else None
        row["valid"] = est["valid"] if est is not None else None
        out_cells.append(row)
    ok = [c[col] for c in out_cells if c[col] is not None]
    n_feas = int(feasible.sum())
    n_sim = int(simulated.sum())
    summary = {
        "cells": len(cells),
        "feasible": n_feas,
        "simulated_ok": len(ok),
        "median": float(np.median(ok)) if ok else None,
        "mean": float(np.mean(ok)) if ok else None,
        "max": float(np.max(ok)) if ok else None,
        "share_diverged": (sum(c["diverged"] for c in out_cells) / n_sim) if n_sim else None,
        "share_infeasible": 1 - n_feas / len(cells),
        "not_simulated_invalid": len(skipped),
        "stabilizer": cfg.stabilizer.kind,
        "lqr": {
            **cfg.lqr.as_dict(),
            "slowest_closed_loop_eigenvalue_real": float(np.real(L.closed_loop_eigenvalues).max()),
            "max_abs_eigenvalue_times_dt": float(np.abs(L.closed_loop_eigenvalues).max() * cfg.sim.dt),
        },
        "seconds": {
            "feasibility": t_feas,
            "feedforward": t1 - t_ff,
            "simulation": t_sim,
            "total": time.perf_counter() - t0,
        },
        "feedforward": ff_info,
        "reference": reference or "solution",
        "error": head,
        "column": col,
        "error_names": names,
    }
    if est_on:
        summary["estimator"] = est_summary
    if any(e is not None and e["estimated"] for e in estimates):
        assert sol is not None  # estimates are the Solution's
        summary["validated_region"] = validated_region_summary(out_cells, sol.tol)
    return {"cells": out_cells, "summary": summary}
