"""The closed loop in discrete time: x+ = f(x, u, w), w+ = s(w, mu), one step per sample.

For a model with ``time = "discrete"`` the controller is the regulator's law at every sample,
``u_k = c(w_k) + K (x_k - pi(w_k))``, with K the discrete-time LQR gain at the trim
(:func:`regsym.closed_loop.simulate.lqr_gain`). The exosystem's samples do not depend on the
plant, so (pi, c) is evaluated once at all of them; the plant is then stepped by its own map.
A run that goes non-finite, leaves the state bound or needs an input outside its bounds stops
there and is marked diverged with the step and the reason. Numerics only: no files, no CLI.
"""

from __future__ import annotations

import numpy as np
import torch

from ..errors import InputError
from ..solution.baseline.common import exo_flow
from ..solution.protocol import Solution, steady_state
from ..solution.steady import feasible_inputs
from .simulate import SimResult

CHUNK = 2048  # samples per evaluation of the Solution (as eval's chunks)


def simulate_discrete(
    sol: Solution, K: np.ndarray, w0, mu, *, steps: int, x_offset=None, state_bound: float = 1e3
) -> SimResult:
    """One run of ``steps`` samples from x_0 = pi(w_0) + offset (a SimResult of one row: t_end is
    the number of steps taken, times the step indices, traces w1, e and u at every step)."""
    gen = sol.gen
    if not gen.discrete:
        raise InputError(gen.folder, "time", f"{gen.name} is in continuous time: simulate it by RK4")
    meta = gen.meta
    mu = np.asarray(mu, dtype=float)
    W = exo_flow(gen, w0, mu, np.arange(steps + 1))  # w_k = R^k w_0: the tone turned by k steps' angle
    Pi = np.zeros((steps + 1, len(meta["states"])))
    C = np.zeros((steps + 1, len(meta["inputs"])))
    for a in range(0, steps + 1, CHUNK):  # (pi, c) at every sample, a chunk at a time
        ss = steady_state(sol, W[a : a + CHUNK], np.repeat(mu[None], len(W[a : a + CHUNK]), 0))
        Pi[a : a + CHUNK] = np.column_stack([ss[n] for n in meta["states"]])
        C[a : a + CHUNK] = np.column_stack([ss[n] for n in meta["inputs"]])
    x = Pi[0] + (0.0 if x_offset is None else np.asarray(x_offset, dtype=float))
    E, U = [], []
    reason = ""
    m_t = torch.as_tensor(mu)
    with torch.no_grad():
        for k in range(steps + 1):
            u = C[k] + K @ (x - Pi[k])
            e = gen.torch.output(torch.as_tensor(x), torch.as_tensor(W[k]), m_t).numpy()
            if not (np.all(np.isfinite(x)) and np.max(np.abs(x)) <= state_bound):
                reason = f"state non-finite or beyond {state_bound:g}"
            elif not feasible_inputs(gen, u):
                reason = "input outside its bounds"
            if reason:
                break
            E.append(e)
            U.append(u)
            if k < steps:
                x = gen.torch.dynamics(torch.as_tensor(x), torch.as_tensor(u), torch.as_tensor(W[k]), m_t).numpy()
    E_arr = np.abs(np.array(E)) if E else np.full((1, int(meta["errors"])), np.nan)
    n_ok = len(E)
    return SimResult(
        t_end=np.array([float(n_ok if reason else steps)]),  # the step it stopped at, or every step
        diverged=np.array([bool(reason)]),
        reason=[reason],
        mean_abs_error=np.mean(E_arr, axis=0)[None],
        max_abs_error=np.max(E_arr, axis=0)[None],
        times=np.arange(n_ok, dtype=float),
        traces={"w1": W[:n_ok, 0][None], "e": np.array(E)[None], "u": np.array(U)[None]},
    )
