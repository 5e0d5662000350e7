"""The closed loop in discrete time: x+ = f(x, u, w), w+ = s(w, mu), one step per sample.

For a model with ``time = "discrete"`` the controller is the regulator's law at every sample,
``u_k = c(w_k) + K (x_k - pi(w_k))``, with K the discrete-time LQR gain at the trim
(:func:`regsym.closed_loop.simulate.lqr_gain`). The exosystem's samples do not depend on the
plant, so (pi, c) is evaluated once at all of them; the plant is then stepped by its own map,
every run of a batch at once (the grid's cells). A run that goes non-finite, leaves the state
bound or needs an input outside its bounds stops there and is marked diverged with the step and
the reason. Numerics only: no files, no CLI.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..errors import InputError
from ..solution.baseline.common import exo_flow
from ..solution.protocol import Solution, steady_state
from ..solution.steady import feasible_inputs
from .simulate import SimResult

CHUNK = 2048  # samples per evaluation of the Solution (as eval's chunks)


def _feedforward(sol: Solution, W: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pi [K, n], c [K, m]) of ``sol`` at the samples W [K, nw], all at mu [p], a chunk at a time."""
    meta = sol.gen.meta
    Pi = np.zeros((len(W), len(meta["states"])))
    C = np.zeros((len(W), len(meta["inputs"])))
    for a in range(0, len(W), CHUNK):
        Wa = W[a : a + CHUNK]
        ss = steady_state(sol, Wa, np.repeat(mu[None], len(Wa), 0))
        Pi[a : a + CHUNK] = np.column_stack([ss[n] for n in meta["states"]])
        C[a : a + CHUNK] = np.column_stack([ss[n] for n in meta["inputs"]])
    return Pi, C


def simulate_discrete(
    sol: Solution | Sequence[Solution],
    K: np.ndarray,
    w0,
    mu,
    *,
    steps: int,
    x_offset=None,
    state_bound: float = 1e3,
    progress=None,
) -> SimResult:
    """Runs of ``steps`` samples from x_0 = pi(w_0) + offset, one per row of ``w0`` [B, nw] and
    ``mu`` [B, p] (one run: vectors). ``sol`` is the Solution every run tracks, or one Solution
    per run (a grid's reference: each cell's own orbit).

    A SimResult of B rows: t_end the number of steps taken (``steps``, or the step a run stopped
    at), the mean and max |e_k| over the samples it took (mean NaN where it diverged), times the
    step indices 0 .. steps (up to the last step any run reached) and traces w1 [B, k], e and u
    [B, k, .] at each (NaN after a run stopped). ``progress({"phase", "step", "of"})`` is told
    every 100 steps and at the last."""
    sols = [sol] if isinstance(sol, Solution) else list(sol)
    gen = sols[0].gen
    if not gen.discrete:
        raise InputError(gen.folder, "time", f"{gen.name} is in continuous time: simulate it by RK4")
    meta = gen.meta
    w0 = np.atleast_2d(np.asarray(w0, dtype=float))
    mu = np.atleast_2d(np.asarray(mu, dtype=float))
    B = len(w0)
    if len(sols) not in (1, B):
        raise ValueError(f"{len(sols)} Solutions for {B} runs: give one, or one per run")
    k_idx = np.arange(steps + 1)
    W = np.stack([exo_flow(gen, w0[b], mu[b], k_idx) for b in range(B)])  # w_k = R^k w_0, [B, steps + 1, nw]
    ff = [_feedforward(sols[b if len(sols) > 1 else 0], W[b], mu[b]) for b in range(B)]
    Pi = np.stack([p for p, _ in ff])
    C = np.stack([c for _, c in ff])
    x = Pi[:, 0] + (0.0 if x_offset is None else np.asarray(x_offset, dtype=float))
    p = int(meta["errors"])
    E = np.full((B, steps + 1, p), np.nan)
    U = np.full((B, steps + 1, len(meta["inputs"])), np.nan)
    alive = np.ones(B, dtype=bool)
    t_end = np.full(B, float(steps))
    reason = [""] * B
    m_t = torch.as_tensor(mu)
    with torch.no_grad():
        for k in range(steps + 1):
            u = C[:, k] + (x - Pi[:, k]) @ K.T
            bad_state = ~(np.all(np.isfinite(x), axis=1) & (np.max(np.abs(x), axis=1) <= state_bound))
            bad = alive & (bad_state | ~feasible_inputs(gen, u))
            for b in np.nonzero(bad)[0]:
                t_end[b] = float(k)
                reason[b] = (
                    f"state non-finite or beyond {state_bound:g}" if bad_state[b] else "input outside its bounds"
                )
            alive &= ~bad
            if not alive.any():
                break
            x = np.where(alive[:, None], x, Pi[:, k])  # a stopped run: held on the steady state (never read)
            u = np.where(alive[:, None], u, C[:, k])
            e = gen.torch.output(torch.as_tensor(x), torch.as_tensor(W[:, k]), m_t).numpy()
            E[alive, k], U[alive, k] = e[alive], u[alive]
            if k < steps:
                x = gen.torch.dynamics(torch.as_tensor(x), torch.as_tensor(u), torch.as_tensor(W[:, k]), m_t).numpy()
            if progress is not None and (k % 100 == 0 or k == steps):
                progress({"phase": "simulation", "step": k, "of": steps})
    absE = np.abs(E)
    taken = ~np.isnan(absE[:, :, 0])  # the samples each run took
    n_taken = np.maximum(taken.sum(axis=1), 1)[:, None]
    mean = np.where(taken[:, :, None], absE, 0.0).sum(axis=1) / n_taken
    mean[~alive] = np.nan
    worst = np.where(taken[:, :, None], absE, -np.inf).max(axis=1)
    worst[~taken.any(axis=1)] = np.nan
    n_rec = int(np.max(np.where(alive, steps + 1, t_end)))
    return SimResult(
        t_end=t_end,
        diverged=~alive,
        reason=reason,
        mean_abs_error=mean,
        max_abs_error=worst,
        times=k_idx[:n_rec].astype(float),
        traces={"w1": W[:, :n_rec, 0], "w": W[:, :n_rec], "e": E[:, :n_rec], "u": U[:, :n_rec]},
    )
