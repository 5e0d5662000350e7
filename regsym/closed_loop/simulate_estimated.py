"""Closed loop with Omega unknown: certainty-equivalence control on the online estimate.

The plant, the exosystem and the estimator (:mod:`regsym.closed_loop.estimator`) are integrated together by
classical RK4, batched over trajectories. The controller sees only the measured
``y = w1 + n`` (``n``: Gaussian, standard deviation ``noise``, drawn once per step and held over
it) and uses the estimate: ``u = c(w_hat, Omega_c) + K (x - pi(w_hat, Omega_c))`` where ``Omega_c``
is Omega_hat clamped to the Solution's range of Omega (it is never evaluated outside it). The plant
starts on the manifold the controller believes in, ``x(0) = pi(w_hat(0), Omega_c(0))`` with
``w_hat(0) = (y(0), 0)``. Rows marked ``known`` run the same loop with (w, Omega) given to the
controller: the comparison, measured the same way and in the same batch.

A model of several tones (and at most one bias) runs the same loop with
:class:`regsym.closed_loop.tone_estimator.ToneEstimator` (:func:`estimator_for`): every tone's
frequency estimated from ``y = c . w`` (each tone's first state plus the bias), each clamped to its
parameter's range; a tone's frequency must be one exosystem parameter (:func:`tone_parameters`).

Divergence is detected as in :mod:`regsym.closed_loop.simulate` (non-finite state, beyond the state bound, an
input outside its bounds): the plant's row is frozen; its exosystem and estimator go on, so
the estimate's convergence is recorded for every row.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from numpy.typing import ArrayLike

from ..errors import InputError, OptionError
from ..solution.feedforward import as_feedforward
from .estimator import FrequencyEstimator
from .run_stats import AdaptiveResult, RunStats
from .simulate import PROGRESS_STEPS, check_horizon
from .tone_estimator import ToneEstimator, tone_order

CONVERGED_TOL = 1e-3  # |Omega_hat - Omega| below this from some time to the end: converged


def tone_parameters(gen, lo, hi) -> list[int]:
    """The index of the exosystem parameter that is each tone's frequency (Om_k = mu[p_k] at two
    points of the box [lo, hi]); InputError naming the tone whose frequency is none of them."""
    from ..solution.baseline.common import tone_frequencies

    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    pts = [lo + (hi - lo) * f for f in (0.3, 0.7)]
    oms = [tone_frequencies(gen, m) for m in pts]
    names, states = gen.meta["exo_params"], gen.meta["exo_states"]
    out = []
    for k, (i, j) in enumerate(gen.tones):
        hits = [p for p in range(len(lo)) if all(np.isclose(o[k], m[p], rtol=1e-12, atol=0) for o, m in zip(oms, pts))]
        if not hits:
            raise InputError(
                gen.folder,
                f"tone ({states[i]}, {states[j]})",
                f"its frequency is none of the exosystem parameters ({', '.join(names)}): the estimator "
                "estimates each tone's frequency as one parameter",
            )
        out.append(hits[0])
    return out


def tone_ranges(sol, where) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """(lo [T], hi [T], the parameter of each tone) of a several-tone Solution whose every tone's
    frequency may be estimated: each tone's parameter's range in the Solution's region; InputError
    naming ``where`` for a Solution at one value of one of them (a baseline), a tone whose
    frequency is no parameter, more than one bias, or tones whose ranges overlap."""
    gen = sol.gen
    reg = sol.region()
    lo, hi = np.asarray(reg.mu_lo, dtype=float), np.asarray(reg.mu_hi, dtype=float)
    idx = tone_parameters(gen, lo, hi)
    names = gen.meta["exo_params"]
    for p in idx:
        if not hi[p] > lo[p]:
            raise InputError(
                where,
                f"{sol.kind} Solution",
                f"valid at {names[p]} = {lo[p]:g} only: with the tones' frequencies estimated online the "
                "controller needs a Solution over a range of each (a PINN trained over them)",
            )
    if len(gen.biases) > 1:
        raise InputError(
            where, "exosystem", "the estimator takes at most one bias (one measured signal sees their sum)"
        )
    tone_order(lo[idx], hi[idx], [names[p] for p in idx])
    return lo[idx], hi[idx], idx


def estimator_for(sol, where, gains=None):
    """The estimator of the Solution's exosystem: one tone, :class:`FrequencyEstimator` (with
    :class:`EstimatorGains` ``gains``), its range :func:`omega_range`; several tones,
    :class:`regsym.closed_loop.tone_estimator.ToneEstimator` (``gains`` a ToneGains) measuring
    each tone's first state plus the bias, its ranges :func:`tone_ranges`. Returns (estimator,
    (lo, hi), the index of each tone's parameter)."""
    gen = sol.gen
    if gen.one_tone:
        return FrequencyEstimator(gains), omega_range(sol, where), [0]
    lo, hi, idx = tone_ranges(sol, where)
    nw = len(gen.meta["exo_states"])
    c = np.zeros(nw)
    for i, _ in gen.tones:
        c[i] = 1.0
    for b in gen.biases:
        c[b] = 1.0
    names = [gen.meta["exo_params"][p] for p in idx]
    bias = gen.biases[0] if gen.biases else None
    est = ToneEstimator(gen.tones, bias, nw, c, lo, hi, gains, names=names, params=idx)
    return est, (lo, hi), idx


def omega_range(sol, where) -> tuple[float, float]:
    """The range [lo, hi] of Omega that ``sol`` is valid over (its region's, a PINN's trained range);
    InputError naming ``where`` (its folder) unless that is a finite range of more than one value:
    a Solution for one Omega only (an orbit, disc or Taylor baseline) cannot follow an estimate of
    Omega."""
    names = list(sol.gen.meta["exo_params"])
    if sol.gen.family:
        raise InputError(
            where,
            "family",
            f"estimating Omega on a family of plants ({', '.join(sol.gen.family)}) is not supported yet",
        )
    if names != ["Omega"]:
        raise InputError(
            where,
            "exo_params",
            "estimating Omega needs exactly one exosystem parameter, named Omega "
            f"(this model has {', '.join(names) or 'none'})",
        )
    if list(sol.gen.meta["exo_states"]) and len(sol.gen.meta["exo_states"]) != 2:
        raise InputError(where, "exo_states", "the estimator needs the two-state harmonic exosystem (w1, w2)")
    reg = sol.region()
    lo, hi = float(reg.mu_lo[0]), float(reg.mu_hi[0])
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise InputError(
            where,
            f"{sol.kind} Solution",
            f"declares no finite range of Omega ([{lo:g}, {hi:g}]): with Omega estimated online "
            "the controller needs a Solution over a range",
        )
    if not hi > lo:
        raise InputError(
            where,
            f"{sol.kind} Solution",
            f"valid at Omega = {lo:g} only: with Omega estimated online the controller needs a "
            "Solution over a range of Omega (a PINN trained over one)",
        )
    return lo, hi


@dataclass
class EstimatedResult(AdaptiveResult):
    omega_final: np.ndarray  # [B] Omega_hat(T) (the true Omega when known); several tones [B, T]
    t_converged: np.ndarray  # [B] first time after which |Omega_hat - Omega| < tol to the end; nan: never
    time_clamped: np.ndarray  # [B] seconds with Omega_hat outside the Solution's range (clamped)
    times: np.ndarray | None = None
    traces: dict = field(default_factory=dict)


def simulate_estimated(
    gen,
    feedforward,
    K,
    w0,
    mu,
    *,
    omega_range: tuple,
    estimator: FrequencyEstimator | ToneEstimator | None = None,
    omega0: ArrayLike = 1.0,
    noise: ArrayLike = 0.0,
    known: ArrayLike = False,
    seed: int = 0,
    T: float = 60.0,
    dt: float = 0.01,
    state_bound: float = 1e3,
    controller=None,
    record_every: int = 0,
    tol: float = CONVERGED_TOL,
    progress=None,
) -> EstimatedResult:
    """Batched RK4 of plant + exosystem + estimator. ``w0`` [B, 2], ``mu`` [B, 1] the true
    exosystem; ``omega0`` the initial guesses, ``noise`` the measurement's standard deviation (m)
    and ``known`` (rows whose controller is given the true w and Omega: the comparison), each a
    number or one per row; ``controller(x, w, mu) -> u``, when given, replaces ``c + K (x - pi)``
    and is called with the estimate (w_hat, Omega_c). ``progress`` as for
    :func:`regsym.closed_loop.simulate.simulate`."""
    steps = check_horizon(T, dt)
    record_every = min(record_every, steps)  # a run shorter than the interval records its last step
    several = not gen.one_tone
    if estimator is None and several:
        raise InputError("estimator", "none", "several tones need their ToneEstimator (estimator_for)")
    estimator = estimator or FrequencyEstimator()
    if as_feedforward(feedforward).row_aligned:
        raise InputError(
            "feedforward",
            "row-aligned",
            "one Solution per row has one Omega per row: it cannot follow an estimate of Omega",
        )
    f, s, h = gen.torch.dynamics, gen.torch.exo_field, gen.torch.output
    w = torch.tensor(np.array(np.atleast_2d(w0), dtype=float))
    mu = torch.tensor(np.array(np.atleast_2d(mu), dtype=float))
    Bn = len(w)
    Kt = torch.as_tensor(K, dtype=torch.float64)
    lo = torch.as_tensor(np.atleast_1d(np.asarray(omega_range[0], dtype=float)))
    hi = torch.as_tensor(np.atleast_1d(np.asarray(omega_range[1], dtype=float)))
    idx = list(estimator.params)  # each tone's frequency's column of mu
    sigma = np.broadcast_to(np.asarray(noise, dtype=float), (Bn,)).copy()
    if not np.all(np.isfinite(sigma) & (sigma >= 0)):
        raise OptionError("noise", str(noise), "must be a finite number >= 0 (metres)")
    known = torch.as_tensor(np.broadcast_to(np.asarray(known, dtype=bool), (Bn,)).copy())
    rng = np.random.default_rng(seed)
    draw = (lambda: torch.as_tensor(sigma * rng.standard_normal(Bn))) if sigma.any() else (lambda: torch.zeros(Bn))
    nT = len(idx)
    om0 = torch.as_tensor(np.broadcast_to(np.asarray(omega0, dtype=float).reshape(-1, nT), (Bn, nT)).copy())
    y0 = estimator.measure(w) + draw()
    eta = estimator.initial_guess(y0, om0)
    om_truth = mu[:, idx]  # [B, T]: each tone's true frequency

    def omega_hat(eta):  # [B, T], not clamped to the Solution's range; the truth on the known rows
        return torch.where(known.unsqueeze(1), om_truth, estimator.omegas(eta, clamp=False))

    def belief(eta, w):  # what the controller uses: (w_hat, mu with each Omega_c), or (w, mu) on the known rows
        m = mu.clone()
        m[:, idx] = torch.maximum(torch.minimum(omega_hat(eta), hi), lo)
        return torch.where(known.unsqueeze(1), w, estimator.w_hat(eta)), m

    def control(x, eta, w):
        wh, mh = belief(eta, w)
        if controller is not None:
            return controller(x, wh, mh)
        pi, c = feedforward(wh, mh)
        return c + (x - pi) @ Kt.T

    def rhs(x, w, eta, n):
        u = control(x, eta, w)
        return f(x, u, w, mu), s(w, mu), estimator.rhs(eta, estimator.measure(w) + n), u

    x = feedforward(*belief(eta, w))[0].clone()
    stats = RunStats(h(x, w, mu).abs(), steps, dt, T, state_bound)
    om_true = om_truth.numpy()
    last_bad = np.where(np.abs(omega_hat(eta).numpy() - om_true).max(1) >= tol, 0, -1)
    lo_n, hi_n = lo.numpy(), hi.numpy()
    clamped = np.zeros(Bn)
    rec_t, rec = [], {"e": [], "w1": [], "u": [], "omega_hat": [], "w_hat": []}
    for k in range(1, steps + 1):
        n = draw()
        k1x, k1w, k1e, u1 = rhs(x, w, eta, n)
        k2x, k2w, k2e, _ = rhs(x + 0.5 * dt * k1x, w + 0.5 * dt * k1w, eta + 0.5 * dt * k1e, n)
        k3x, k3w, k3e, _ = rhs(x + 0.5 * dt * k2x, w + 0.5 * dt * k2w, eta + 0.5 * dt * k2e, n)
        k4x, k4w, k4e, _ = rhs(x + dt * k3x, w + dt * k3w, eta + dt * k3e, n)
        xn = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        w = w + dt / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
        om_c = omega_hat(eta).numpy()
        clamped += dt * ((om_c < lo_n) | (om_c > hi_n)).any(1)
        eta = eta + dt / 6 * (k1e + 2 * k2e + 2 * k3e + k4e)
        stats.stop(gen, xn, u1, k)
        x = torch.where(stats.alive.unsqueeze(1), xn, x)
        stats.add(h(x, w, mu).abs(), k)
        err = np.abs(omega_hat(eta).numpy() - om_true).max(1)
        last_bad[err >= tol] = k
        if record_every and k % record_every == 0:
            rec_t.append(k * dt)
            rec["e"].append(h(x, w, mu).numpy().copy())
            rec["w1"].append(w[:, 0].numpy().copy())
            rec["u"].append(control(x, eta, w).numpy().copy())
            rec["omega_hat"].append(omega_hat(eta).numpy().copy() if several else omega_hat(eta).numpy()[:, 0].copy())
            rec["w_hat"].append(belief(eta, w)[0].numpy().copy())
        if progress is not None and (k % PROGRESS_STEPS == 0 or k == steps):
            progress({"phase": "simulation", "step": k, "of": steps})
    t_conv = np.where(last_bad >= steps, np.nan, (last_bad + 1) * dt)
    res = EstimatedResult(
        **stats.fields(),
        omega_final=omega_hat(eta).numpy().copy() if several else omega_hat(eta).numpy()[:, 0].copy(),
        t_converged=t_conv,
        time_clamped=clamped,
    )
    if record_every:
        res.times = np.array(rec_t)
        res.traces = {k: np.stack(v, axis=1) for k, v in rec.items()}
    return res
