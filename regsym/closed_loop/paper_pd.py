"""The paper's stabilizer of section V for the helicopter, mapped to its four inputs.

The paper commands a body torque and a body force (its eq. after (u)):

    tau_cmd = J (tau_ff(w) - K_r1 (q - pi_q(w)) - K_r2 omega) + omega x J omega
    f_cmd   = f_ff(w) + R(q)^T (-K_l1 (p - pi_p(w)) - K_l2 v)

With J omega' = tau - omega x J omega and m v' = R f (gravity included in f), these are
acceleration commands; regsym reads tau_ff as the steady angular acceleration and f_ff
as the steady body force (both from the plant's own generated field at (pi(w), c(w))):

    omega'_cmd = omega'_ss(w) - K_r1 (q - pi_q) - K_r2 omega
    v'_cmd     = R(q) R(pi_q)^T v'_ss(w) + (-K_l1 (p - pi_p) - K_l2 v) / m

Six commands, four inputs: the body x and y force cannot be set independently of the
torques (u_a and u_b tilt the thrust), so the allocation honours the three angular
accelerations and the translational acceleration along the thrust axis b3 = R(q) e3,
a square 4 x 4 system in u solved by Newton from c(w) on the generated field. The
horizontal position is then not fed back (the paper's law has no attitude outer loop).

``relative=True`` damps omega - pi_omega and v - pi_v instead of omega and v: then u = c
exactly on the manifold. As printed (relative=False), K_l2 v acts on the steady vertical
velocity and leaves a forced error of about K_l2 |v| / |K_l1 - m Omega^2| even with the
exact regulator (docs/closed-loop.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from ..errors import InputError
from ..symbolic.generated import Generated

STABILIZERS = ("lqr", "paper", "paper-relative")
ALLOCATION_TOL = 1e-8  # max |angular / thrust-axis acceleration| miss accepted from the allocation
PAPER_GAINS = {"K_r1": 2.0, "K_r2": 0.1, "K_l1": 20.0, "K_l2": 0.01}
_NEEDED = ["px", "py", "pz", "vx", "vy", "vz", "phi", "theta", "psi", "wx", "wy", "wz"]


def _rotation_zyx(phi, theta, psi):
    """Body -> inertial, R = Rz(psi) Ry(theta) Rx(phi), as models/helicopter.py builds it: [B, 3, 3]."""
    cf, sf, ct, st, cp, sp = (
        torch.cos(phi),
        torch.sin(phi),
        torch.cos(theta),
        torch.sin(theta),
        torch.cos(psi),
        torch.sin(psi),
    )
    return torch.stack(
        [
            torch.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], -1),
            torch.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], -1),
            torch.stack([-st, ct * sf, ct * cf], -1),
        ],
        -2,
    )


@dataclass
class PaperPD:
    gen: Generated
    feedforward: Callable  # (w, mu) -> (pi, c)
    mass: float
    gains: dict
    relative: bool = False
    newton_iterations: int = 2

    def __post_init__(self):
        names = self.gen.meta["states"]
        missing = [n for n in _NEEDED if n not in names]
        if missing or len(self.gen.meta["inputs"]) != 4:
            raise InputError(
                self.gen.name,
                "stabilizer",
                f"the paper's law needs the helicopter's 12 states and 4 inputs (missing: {', '.join(missing) or '-'})",
            )
        ix = {n: names.index(n) for n in _NEEDED}
        self.ip = [ix["px"], ix["py"], ix["pz"]]
        self.iv = [ix["vx"], ix["vy"], ix["vz"]]
        self.iq = [ix["phi"], ix["theta"], ix["psi"]]
        self.iw = [ix["wx"], ix["wy"], ix["wz"]]

    def _targets(self, x, w, mu, pi, c):
        k = self.gains
        f = self.gen.torch.dynamics
        ss = f(pi, c, w, mu)  # steady accelerations
        q, q_ss = x[:, self.iq], pi[:, self.iq]
        om, v = x[:, self.iw], x[:, self.iv]
        if self.relative:
            om, v = om - pi[:, self.iw], v - pi[:, self.iv]
        alpha = ss[:, self.iw] - k["K_r1"] * (q - q_ss) - k["K_r2"] * om
        R, R_ss = _rotation_zyx(*q.unbind(-1)), _rotation_zyx(*q_ss.unbind(-1))
        a_ff = (R @ R_ss.transpose(-1, -2) @ ss[:, self.iv, None]).squeeze(-1)
        a = a_ff + (-k["K_l1"] * (x[:, self.ip] - pi[:, self.ip]) - k["K_l2"] * v) / self.mass
        return alpha, a, R[:, :, 2]  # b3 = R e3

    def _gap(self, u, x, w, mu, alpha, a, b3):
        acc = self.gen.torch.dynamics(x, u, w, mu)
        return torch.cat([acc[:, self.iw] - alpha, ((acc[:, self.iv] - a) * b3).sum(-1, keepdim=True)], -1)

    def __call__(self, x, w, mu):
        """u [B, 4]: Newton on the 4 x 4 allocation, Jacobian by central differences in one batched call.

        Its own Newton, not :func:`regsym.solution.steady.newton` or
        :func:`regsym.solution.baseline.common.newton_solve`
        (one system at a time, numpy on the CPU, converged by a test): it runs at every RK4 stage of
        the closed loop, on B systems at once in torch on the simulation's device, from the
        feedforward c(w), at or near the root while the state is near the manifold. So a fixed
        ``newton_iterations`` of plain steps (quadratic convergence from there), no line search and
        no per-row branch (no device-to-host sync); a row the steps do not bring within
        ALLOCATION_TOL is NaN, not retried."""
        pi, c = self.feedforward(w, mu)
        args = self._targets(x, w, mu, pi, c)
        B, m = c.shape
        rep = lambda t: t.repeat(2 * m + 1, *([1] * (t.dim() - 1)))  # noqa: E731
        big = (rep(x), rep(w), rep(mu), *(rep(t) for t in args))
        u = c.clone()
        for _ in range(self.newton_iterations):
            h = 1e-6 * torch.clamp(u.abs(), min=1.0)  # [B, m]
            E = torch.diag_embed(h)  # [B, m, m]
            U = torch.cat([u, *(u + E[:, k] for k in range(m)), *(u - E[:, k] for k in range(m))])
            G = self._gap(U, *big).reshape(2 * m + 1, B, m)
            Jac = ((G[1 : m + 1] - G[m + 1 :]) / (2 * h.T[:, :, None])).permute(1, 2, 0)  # [B, rows, inputs]
            u = u - torch.linalg.solve_ex(Jac, G[0])[0]
        gap = self._gap(u, x, w, mu, *args).abs().amax(-1)
        return torch.where((gap > ALLOCATION_TOL)[:, None], torch.nan, u)  # not allocatable: the run diverges


def paper_pd(gen: Generated, feedforward, *, relative: bool = False, gains: dict | None = None) -> PaperPD:
    """The paper's law for a helicopter-shaped model; the mass is the model file's parameter ``m``."""
    from ..symbolic.model import load_model

    model = load_model(gen.name)
    mass = {str(k): float(v) for k, v in model.params.items()}.get("m")
    if mass is None:
        raise InputError(model.path, "params", "the paper's stabilizer needs the mass parameter 'm'")
    return PaperPD(gen, feedforward, mass, {**PAPER_GAINS, **(gains or {})}, relative=relative)


def stabilizer_controller(kind: str, gen: Generated, feedforward):
    """None for the LQR law of regsym.closed_loop.simulate (the default), else the paper's law as a controller."""
    if kind not in STABILIZERS:
        raise InputError("stabilizer", kind, f"choose one of {', '.join(STABILIZERS)}")
    if kind == "lqr":
        return None
    return paper_pd(gen, feedforward, relative=kind == "paper-relative")
