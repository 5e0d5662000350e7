"""Adaptive regulation over a family of plants: the member estimated online, the operator evaluated at it.

A model with a ``family`` (docs/new-model.md) has plant parameters theta as columns of mu. Where
the plant flying is a member the regulator does not know, the controller is certainty
equivalence on an online estimate theta_hat:

    u = c(w, mu_hat) + K (x - pi(w, mu_hat)),    mu_hat = mu with theta_hat (clamped to the family's range),

and theta_hat comes from a state predictor (the plant's state is measured, as the LQR needs):

    x_hat' = f(x, u, w, mu_hat) - lam (x_hat - x),
    theta_hat' = -gamma G^T (x_hat - x) / (rho + |G|^2),    G = df/dtheta (x, u, w, mu_hat),

with G by central differences of the generated dynamics. With eps = x_hat - x,
``eps' = -lam eps + f(mu_hat) - f(mu)``: where f is affine in theta, ``f(mu_hat) - f(mu) = G
theta_tilde`` and V = |eps|^2 / 2 + |theta_tilde|^2 / (2 gamma') decreases (a normalised gradient
identifier), so theta_hat converges wherever G is persistently exciting (a nonzero df/dtheta
along the run: a mass under a thrust always is); elsewhere it is the same law on the
linearisation. theta_hat is projected onto the family's range after every step; the plant runs at
its own member ``plant_mu``. Integrated by classical RK4, batched over runs, with the divergence
checks of :mod:`regsym.closed_loop.simulate`. Numerics only: no files, no CLI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from ..errors import InputError
from ..solution.feedforward import as_feedforward
from .run_stats import AdaptiveResult, RunStats
from .simulate import PROGRESS_STEPS, check_horizon

CONVERGED_TOL = 1e-3  # |theta_hat - theta| relative to max(1, |theta|) below this to the end: converged


@dataclass(frozen=True)
class MemberGains:
    """The member estimator's gains: the predictor's error pole ``observer_bandwidth`` (lam, 1/s),
    the adaptation ``gain`` (gamma, 1/s) and the normalisation floor ``rho``."""

    observer_bandwidth: float = 2.0
    gain: float = 5.0
    rho: float = 1e-6

    def check(self, where: str = "member estimator") -> None:
        """InputError naming ``where`` unless every gain is a finite positive number."""
        for name in ("observer_bandwidth", "gain", "rho"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise InputError(where, name, f"must be a finite positive number, got {v!r}")


@dataclass
class MemberResult(AdaptiveResult):
    member_final: np.ndarray  # [B, q] theta_hat(T) (nan: the run stopped)
    t_converged: np.ndarray  # [B] first time after which theta_hat is within tol to the end; nan: never or stopped
    times: np.ndarray | None = None
    traces: dict = field(default_factory=dict)


def family_columns(gen) -> tuple[list[int], np.ndarray, np.ndarray]:
    """(the family parameters' columns of mu, their ranges' lows, highs); InputError for a model
    without a family."""
    if not gen.family:
        raise InputError(gen.folder, "family", f"{gen.name} declares no family: there is no member to estimate")
    names = list(gen.meta["exo_params"])
    ranges = gen.meta["exo_param_ranges"]
    idx = [names.index(p) for p in gen.family]
    lo = np.array([float(ranges[p][0]) for p in gen.family])
    hi = np.array([float(ranges[p][1]) for p in gen.family])
    return idx, lo, hi


def simulate_member_estimated(
    gen,
    feedforward,
    K,
    w0,
    mu,
    *,
    plant_mu,
    bounds: tuple | None = None,
    gains: MemberGains | None = None,
    T: float = 60.0,
    dt: float = 0.01,
    state_bound: float = 1e3,
    record_every: int = 0,
    tol: float = CONVERGED_TOL,
    progress=None,
) -> MemberResult:
    """Batched RK4 of plant, exosystem, predictor and estimate. ``w0`` [B, nw]; ``mu`` [B, p] the
    exosystem's parameters with the regulator's initial member (theta_hat(0)); ``plant_mu`` [B, p]
    the plant's (the same exosystem parameters, its own member). ``feedforward(w, mu) -> (pi, c)``
    is evaluated at every stage with the estimate; ``bounds`` (lo [q], hi [q]) the range it is
    projected onto (default: the family's; a Solution valid over less: its). ``progress`` as for
    :func:`regsym.closed_loop.simulate.simulate`."""
    gains = gains or MemberGains()
    gains.check()
    steps = check_horizon(T, dt)
    record_every = min(record_every, steps)  # a run shorter than the interval records its last step
    feedforward = as_feedforward(feedforward)
    if feedforward.row_aligned:
        raise InputError(
            "feedforward", "row-aligned", "one Solution per row has one member: it cannot follow an estimate"
        )
    gen.require_continuous("the member estimator (an RK4 closed loop)")
    idx, lo_n, hi_n = family_columns(gen)
    if bounds is not None:
        lo_n, hi_n = np.asarray(bounds[0], dtype=float), np.asarray(bounds[1], dtype=float)
    f, s, h = gen.torch.dynamics, gen.torch.exo_field, gen.torch.output
    w = torch.tensor(np.array(np.atleast_2d(w0), dtype=float))
    mu = torch.tensor(np.array(np.atleast_2d(mu), dtype=float))
    mp = torch.tensor(np.array(np.atleast_2d(plant_mu), dtype=float))
    others = [k for k in range(mu.shape[1]) if k not in idx]
    if not torch.equal(mu[:, others], mp[:, others]):
        raise InputError("plant_mu", "exosystem parameters", "the plant and the regulator see the same exosystem")
    q = len(idx)
    Kt = torch.as_tensor(K, dtype=torch.float64)
    lo, hi = torch.as_tensor(lo_n), torch.as_tensor(hi_n)
    lam, gamma, rho = gains.observer_bandwidth, gains.gain, gains.rho
    step_h = 1e-6 * torch.maximum(torch.ones(q, dtype=torch.float64), torch.maximum(lo.abs(), hi.abs()))

    def believed(th):  # mu with the (clamped) estimate
        m = mu.clone()
        m[:, idx] = torch.maximum(torch.minimum(th, hi), lo)
        return m

    def rhs(x, w, xh, th):
        mh = believed(th)
        pi, c = feedforward(w, mh)
        u = c + (x - pi) @ Kt.T
        fh = f(x, u, w, mh)
        G = torch.stack(  # df/dtheta_j at the estimate, by central differences: [B, n, q]
            [
                (f(x, u, w, _shift(mh, i, step_h[j])) - f(x, u, w, _shift(mh, i, -step_h[j]))) / (2 * step_h[j])
                for j, i in enumerate(idx)
            ],
            dim=-1,
        )
        eps = xh - x
        dth = -gamma * torch.einsum("bnq,bn->bq", G, eps) / (rho + (G**2).sum(dim=(1, 2)))[:, None]
        return f(x, u, w, mp), s(w, mu), fh - lam * eps, dth, u

    x = feedforward(w, believed(mu[:, idx]))[0].clone()
    xh, th = x.clone(), mu[:, idx].clone()
    truth = mp[:, idx].numpy()
    scale = np.maximum(1.0, np.abs(truth))
    stats = RunStats(h(x, w, mp).abs(), steps, dt, T, state_bound)
    last_bad = np.where((np.abs(th.numpy() - truth) / scale).max(1) >= tol, 0, -1)
    rec_t, rec = [], {"e": [], "w1": [], "u": [], "member_hat": []}
    for k in range(1, steps + 1):
        k1 = rhs(x, w, xh, th)
        k2 = rhs(x + 0.5 * dt * k1[0], w + 0.5 * dt * k1[1], xh + 0.5 * dt * k1[2], th + 0.5 * dt * k1[3])
        k3 = rhs(x + 0.5 * dt * k2[0], w + 0.5 * dt * k2[1], xh + 0.5 * dt * k2[2], th + 0.5 * dt * k2[3])
        k4 = rhs(x + dt * k3[0], w + dt * k3[1], xh + dt * k3[2], th + dt * k3[3])
        xn, w, xhn, thn = (
            v + dt / 6 * (a + 2 * b + 2 * c + d)
            for v, a, b, c, d in zip((x, w, xh, th), k1[:4], k2[:4], k3[:4], k4[:4])
        )
        thn = torch.maximum(torch.minimum(thn, hi), lo)  # projected onto the family's range
        stats.stop(gen, xn, k1[4], k)
        live = stats.alive.unsqueeze(1)  # a stopped run's plant, predictor and estimate stay where it stopped
        x, xh, th = torch.where(live, xn, x), torch.where(live, xhn, xh), torch.where(live, thn, th)
        stats.add(h(x, w, mp).abs(), k)
        last_bad[(np.abs(th.numpy() - truth) / scale).max(1) >= tol] = k
        if record_every and k % record_every == 0:
            rec_t.append(k * dt)
            rec["e"].append(h(x, w, mp).numpy().copy())
            rec["w1"].append(w[:, 0].numpy().copy())
            rec["u"].append(k1[4].numpy().copy())
            rec["member_hat"].append(th.numpy().copy())
        if progress is not None and (k % PROGRESS_STEPS == 0 or k == steps):
            progress({"phase": "simulation", "step": k, "of": steps})
    stopped = ~stats.alive.numpy()
    final = th.numpy().copy()
    final[stopped] = np.nan  # a stopped run has no final estimate
    res = MemberResult(
        **stats.fields(),
        member_final=final,
        t_converged=np.where((last_bad >= steps) | stopped, np.nan, (last_bad + 1) * dt),
    )
    if record_every:
        res.times = np.array(rec_t)
        res.traces = {k: np.stack(v, axis=1) for k, v in rec.items()}
    return res


def _shift(m: torch.Tensor, col: int, by) -> torch.Tensor:
    """``m`` with column ``col`` moved by ``by``."""
    out = m.clone()
    out[:, col] = out[:, col] + by
    return out
