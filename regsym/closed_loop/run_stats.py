"""What a batched RK4 closed loop with an online estimate records of each run: where it stopped and
why, and its mean |e| over the whole horizon and over the last third (trapezoidal), and its max.

Shared by the loops with Omega estimated (:mod:`regsym.closed_loop.simulate_estimated`) and with
the member estimated (:mod:`regsym.closed_loop.member_estimator`). Numerics only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..solution.steady import feasible_inputs


@dataclass
class AdaptiveResult:
    """What a run with an online estimate reports of the closed loop (the estimate's own fields in
    the subclasses)."""

    t_end: np.ndarray  # [B] time the plant reached (T unless diverged)
    diverged: np.ndarray  # [B] bool
    reason: list  # [B]
    mean_abs_error: np.ndarray  # [B, p] mean |e_k| over [0, T] (nan: diverged)
    max_abs_error: np.ndarray  # [B, p]
    mean_abs_error_last: np.ndarray  # [B, p] mean |e_k| over the last third [2T/3, T] (nan: diverged)


class RunStats:
    """Per-run bookkeeping over ``steps`` RK4 steps of ``dt`` (horizon T): :meth:`stop` marks the runs whose
    next state or input is bad, :meth:`add` takes the errors |e| after each step; :meth:`fields`
    gives what an :class:`AdaptiveResult` reports of them."""

    def __init__(self, e0: torch.Tensor, steps: int, dt: float, T: float, state_bound: float):
        B = len(e0)
        self.steps, self.dt, self.state_bound = steps, dt, state_bound
        self.alive = torch.ones(B, dtype=torch.bool)
        self.t_end = np.full(B, float(T))
        self.reason = [""] * B
        self.k_last = int(math.ceil(2 * steps / 3))
        self.sum_e = 0.5 * e0.clone()
        self.sum_last = 0.5 * e0.clone() if self.k_last == 0 else torch.zeros_like(e0)
        self.max_e = e0.clone()
        self.last_e = e0

    def stop(self, gen, xn: torch.Tensor, u: torch.Tensor, k: int) -> None:
        """Mark the live runs whose state after step k is non-finite or beyond the bound, or whose
        input at its start is outside the model's bounds: stopped at (k - 1) dt, with the reason."""
        bad_state = ~torch.isfinite(xn).all(-1) | (xn.abs() > self.state_bound).any(-1)
        bad_input = torch.as_tensor(~feasible_inputs(gen, u.numpy()))
        bad = (bad_state | bad_input) & self.alive
        for j, by_state in zip(bad.nonzero().squeeze(-1).tolist(), bad_state[bad].tolist()):
            self.t_end[j] = (k - 1) * self.dt
            self.reason[j] = (
                f"state non-finite or beyond {self.state_bound:g}" if by_state else "input outside its bounds"
            )
        self.alive &= ~bad

    def add(self, e: torch.Tensor, k: int) -> None:
        """The live runs' |e| after step k into the trapezoidal sums and the max; a run whose error is
        not finite stops there (at (k - 1) dt: its last good state), its sums left out."""
        bad = ~torch.isfinite(e).all(-1) & self.alive
        for j in bad.nonzero().squeeze(-1).tolist():
            self.t_end[j] = (k - 1) * self.dt
            self.reason[j] = "error non-finite"
        self.alive &= ~bad
        a = self.alive
        self.sum_e[a] += (0.5 if k == self.steps else 1.0) * e[a]
        if k >= self.k_last:
            self.sum_last[a] += (0.5 if k in (self.k_last, self.steps) else 1.0) * e[a]
        self.max_e[a] = torch.maximum(self.max_e[a], e[a])
        self.last_e = e

    def fields(self) -> dict:
        """The fields of an :class:`AdaptiveResult`: t_end, diverged, reason, the mean |e| over
        [0, T] and over [2T/3, T] (NaN where a run stopped) and the max |e|, [B, p]."""
        diverged = ~self.alive.numpy()
        mean = (self.sum_e / self.steps).numpy()
        if self.steps > self.k_last:
            mean_last = (self.sum_last / (self.steps - self.k_last)).numpy()
        else:
            mean_last = self.last_e.numpy().copy()
        mean[diverged] = np.nan
        mean_last[diverged] = np.nan
        return {
            "t_end": self.t_end,
            "diverged": diverged,
            "reason": self.reason,
            "mean_abs_error": mean,
            "max_abs_error": self.max_e.numpy(),
            "mean_abs_error_last": mean_last,
        }
