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

CHUNK = 2048  # points per evaluation of the Solution (as eval's chunks)
BLOCK = 65536  # samples of all runs together held at once (the feedforward of a block of steps)


def _feedforward(sol: Solution, W: np.ndarray, MU: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pi [N, n], c [N, m]) of ``sol`` at the points W [N, nw], MU [N, p], a chunk at a time."""
    meta = sol.gen.meta
    Pi = np.zeros((len(W), len(meta["states"])))
    C = np.zeros((len(W), len(meta["inputs"])))
    for a in range(0, len(W), CHUNK):
        ss = steady_state(sol, W[a : a + CHUNK], MU[a : a + CHUNK], validity=False)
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
    record: bool = True,
    progress=None,
) -> SimResult:
    """Runs of ``steps`` samples from x_0 = pi(w_0) + offset, one per row of ``w0`` [B, nw] and
    ``mu`` [B, p] (one run: vectors). ``sol`` is the Solution every run tracks, or one Solution
    per run (a grid's reference: each cell's own orbit).

    A SimResult of B rows: t_end the number of steps taken (``steps``, or the step a run stopped
    at: its state non-finite or beyond ``state_bound``, an input outside its bounds, or its error
    non-finite), the mean and max |e_k| over the samples it took (mean NaN where it stopped).
    With ``record``: times the step indices 0 .. steps (up to the last step any run reached) and
    traces w1 [B, k], w, e and u [B, k, .] at each (NaN after a run stopped); without, no traces
    (memory stays a block of samples, :data:`BLOCK`, whatever the number of runs and steps).
    ``progress({"phase", "step", "of"})`` is told every 100 steps and at the last."""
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
    p, nw = int(meta["errors"]), w0.shape[1]
    sum_e, max_e = np.zeros((B, p)), np.full((B, p), np.nan)
    n_taken = np.zeros(B, dtype=int)
    alive = np.ones(B, dtype=bool)
    t_end = np.full(B, float(steps))
    reason = [""] * B
    rec: dict = {"w": [], "e": [], "u": []}
    m_t = torch.as_tensor(mu)
    x = None
    block = max(1, BLOCK // B)
    with torch.no_grad():
        for a in range(0, steps + 1, block):
            ks = np.arange(a, min(a + block, steps + 1))
            W = np.stack([exo_flow(gen, w0[b], mu[b], ks) for b in range(B)])  # w_k = R^k w_0, [B, L, nw]
            if len(sols) == 1:  # one Solution: every run's samples in one evaluation
                Pi, C = _feedforward(sols[0], W.reshape(-1, nw), np.repeat(mu, len(ks), 0))
                Pi, C = Pi.reshape(B, len(ks), -1), C.reshape(B, len(ks), -1)
            else:
                ff = [_feedforward(sols[b], W[b], np.repeat(mu[b : b + 1], len(ks), 0)) for b in range(B)]
                Pi, C = np.stack([f[0] for f in ff]), np.stack([f[1] for f in ff])
            if x is None:
                x = Pi[:, 0] + (0.0 if x_offset is None else np.asarray(x_offset, dtype=float))
            for j, k in enumerate(ks):
                u = C[:, j] + (x - Pi[:, j]) @ K.T
                e = gen.torch.output(torch.as_tensor(x), torch.as_tensor(W[:, j]), m_t).numpy()
                bad_state = ~(np.all(np.isfinite(x), axis=1) & (np.max(np.abs(x), axis=1) <= state_bound))
                bad_input = ~feasible_inputs(gen, u)
                bad_error = ~np.all(np.isfinite(e), axis=1)
                bad = alive & (bad_state | bad_input | bad_error)
                for b in np.nonzero(bad)[0]:
                    t_end[b] = float(k)
                    reason[b] = (
                        f"state non-finite or beyond {state_bound:g}"
                        if bad_state[b]
                        else ("input outside its bounds" if bad_input[b] else "error non-finite")
                    )
                alive &= ~bad
                if record:
                    rec["w"].append(W[:, j])
                    rec["e"].append(np.where(alive[:, None], e, np.nan))
                    rec["u"].append(np.where(alive[:, None], u, np.nan))
                if not alive.any():
                    break
                ae = np.abs(e[alive])
                sum_e[alive] += ae
                max_e[alive] = np.fmax(max_e[alive], ae)
                n_taken[alive] += 1
                x = np.where(alive[:, None], x, Pi[:, j])  # a stopped run: held on the steady state (never read)
                u = np.where(alive[:, None], u, C[:, j])
                if k < steps:
                    x = gen.torch.dynamics(
                        torch.as_tensor(x), torch.as_tensor(u), torch.as_tensor(W[:, j]), m_t
                    ).numpy()
                if progress is not None and (k % 100 == 0 or k == steps):
                    progress({"phase": "simulation", "step": k, "of": steps})
            if not alive.any():
                break
    mean = sum_e / np.maximum(n_taken, 1)[:, None]
    mean[~alive] = np.nan
    res = SimResult(t_end=t_end, diverged=~alive, reason=reason, mean_abs_error=mean, max_abs_error=max_e)
    if record:
        n_rec = int(np.max(np.where(alive, steps + 1, t_end)))
        res.times = np.arange(n_rec, dtype=float)
        stack = {k: np.stack(v, axis=1)[:, :n_rec] for k, v in rec.items()}
        res.traces = {"w1": stack["w"][:, :, 0], **stack}
    return res
