"""The trained network's optimizers: Adam by epochs, L-BFGS and Levenberg-Marquardt polishes.

Each phase is ``phase(net, loss_fn, W, MU, optim, t0) -> dict``: it trains ``net`` in place on the
training points (W, MU) (choosing its own subset by ``optim``'s seed where it uses one) with the
settings of ``optim``, and returns its history entry (phase, loss, its figures, ``seconds`` since
t0); the caller numbers it, appends it and reports it (train.py). Adam's epoch also takes its
optimizer and the epoch's index (keyword-only): its state lasts over the epochs and the
checkpoints."""

from __future__ import annotations

import time

import numpy as np
import torch

from ...errors import NumericalError
from .config import Optim


class LossNotFinite(NumericalError):
    """An Adam batch whose loss is not finite; train() adds where the last good checkpoint is."""


def seeded_permutation(n: int, seed: int, device: torch.device, m: int | None = None) -> torch.Tensor:
    """A permutation of range(n) (its first ``m``) drawn by a CPU generator seeded with ``seed``,
    then moved to ``device``: the same batches and subsets on every device."""
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    return (perm if m is None else perm[:m]).to(device)


def adam_epoch(net, loss_fn, W, MU, optim: Optim, t0: float, *, adam: torch.optim.Optimizer, epoch: int) -> dict:
    """One Adam epoch over the points in batches of ``optim.batch_size`` (a permutation seeded by
    the epoch), at the learning rate of the epoch (geometric from lr_init to lr_final)."""
    lr = optim.lr_init * (optim.lr_final / optim.lr_init) ** (epoch / max(optim.epochs - 1, 1))
    for g in adam.param_groups:
        g["lr"] = lr
    n = len(W)
    bs = min(optim.batch_size, n)
    perm = seeded_permutation(n, optim.seed * 1000003 + epoch, W.device)
    total, count = 0.0, 0
    for i in range(0, n, bs):
        idx = perm[i : i + bs]
        adam.zero_grad()
        loss, pde, bc = loss_fn(net, W[idx], MU[idx])
        if not torch.isfinite(loss):
            raise LossNotFinite(f"loss became {loss.item()} at epoch {epoch + 1}, batch {i // bs + 1}")
        loss.backward()
        adam.step()
        total += float(loss.detach()) * len(idx)
        count += len(idx)
    return {"phase": "adam", "loss": total / count, "lr": lr, "seconds": time.perf_counter() - t0}


def lbfgs(net, loss_fn, W, MU, optim: Optim, t0: float) -> dict:
    """Full-batch L-BFGS polish (``optim.lbfgs_iterations``) with strong Wolfe line search on
    ``optim.lbfgs_batch`` of the points (a subset drawn by the seed); its entry says why it
    stopped."""
    iterations = optim.lbfgs_iterations
    n = len(W)
    idx = seeded_permutation(n, optim.seed + 7, W.device, min(n, optim.lbfgs_batch))
    Wb, MUb = W[idx], MU[idx]
    opt = torch.optim.LBFGS(
        net.parameters(),
        lr=1.0,
        max_iter=iterations,
        history_size=50,
        tolerance_grad=1e-14,
        tolerance_change=1e-16,
        line_search_fn="strong_wolfe",
    )
    evals = {"n": 0}

    def closure():
        opt.zero_grad()
        loss, _, _ = loss_fn(net, Wb, MUb)
        if not torch.isfinite(loss):
            raise NumericalError("loss became non-finite during L-BFGS")
        loss.backward()
        evals["n"] += 1
        return loss

    before = float(closure().detach())
    opt.step(closure)
    after = float(closure().detach())
    state = opt.state[next(iter(net.parameters()))]
    its = int(state.get("n_iter", 0))
    reason = "max_iter reached" if its >= iterations else "gradient or change below tolerance"
    return {
        "phase": "lbfgs",
        "loss": after,
        "loss_before": before,
        "iterations": its,
        "evaluations": evals["n"],
        "stop": reason,
        "seconds": time.perf_counter() - t0,
    }


GRAM_BLOCKS = 4  # J^T J by this many block rows of its lower triangle (bench: 0.24 s for 0.40 s at 8742 x 1283)


def gram(J: torch.Tensor) -> torch.Tensor:
    """J^T J, symmetric, computed by block rows of its lower triangle (each block of columns against
    the columns up to it) and mirrored: 5/8 of a full product's flops with 4 blocks. Its entries
    differ from ``J.T @ J``'s only by the order of the sums (round-off)."""
    n = J.shape[1]
    edges = [round(i * n / GRAM_BLOCKS) for i in range(GRAM_BLOCKS + 1)]
    A = torch.empty((n, n), dtype=J.dtype, device=J.device)
    for lo, hi in zip(edges, edges[1:]):
        block = J[:, lo:hi].T @ J[:, :hi]  # rows lo:hi of the lower triangle and the diagonal block
        A[lo:hi, :hi] = block
        A[:lo, lo:hi] = block[:, :lo].T
    return A


def levenberg_marquardt(net, loss_fn, W, MU, optim: Optim, t0: float) -> dict:
    """Levenberg-Marquardt (``optim.lm_iterations``) on the weighted residual rows (squared loss,
    input-bound penalty left out) at a subset of the points drawn by the seed: at most
    ``optim.lbfgs_batch`` points and ``optim.lm_rows`` residual rows in all (J^T J costs rows x
    parameters^2; at least 200 points), over the trainable parameters of ``net`` (frozen ones
    stay). The objective is mean r^2 + ``optim.lm_weight_decay`` |p|^2 over the parameters p: a
    Tikhonov term that keeps the weights bounded (without it, saturated hidden units, whose
    columns of J vanish and so are barely damped, grew to 8e4 on the helicopter: near-step units,
    slivers of phase where the jet was wrong by 1e-2 between the error map's nodes; docs/pinn.md).
    Per-point Jacobians by vmap(jacrev); the damped normal equations (J^T J + c I + lam diag(J^T J
    + c I)) dp = -(J^T r + c p), c = m x weight decay, are solved by Cholesky. After an accepted
    step, up to ``optim.lm_extra_steps`` more are taken with the same J and Cholesky factor on the
    new residual (the modified LM of Fan's, each kept only where the objective falls; a J^T r and
    two triangular solves instead of a new J and J^T J): on the helicopter, 200 iterations with 1
    such step reach a loss of 3.8e-8 in 86 s where 300 plain ones reached 3.9e-8 in 120 s (docs/pinn.md). For small
    networks only: the normal matrix is parameters x parameters. ``losses``: mean r^2 before and after each
    accepted step (the trajectory a stopping rule would be judged by). The entry's ``loss`` is mean r^2 (as every
    phase's), ``objective`` with the weight term."""
    iterations = optim.lm_iterations
    n = len(W)
    m = min(n, optim.lbfgs_batch, max(200, optim.lm_rows // loss_fn.n_rows))
    idx = seeded_permutation(n, optim.seed + 11, W.device, m)
    Wb, MUb = W[idx], MU[idx]
    trainable = [(k, p) for k, p in net.named_parameters() if p.requires_grad]
    names = [k for k, _ in trainable]
    shapes = [p.shape for _, p in trainable]
    sizes = [p.numel() for _, p in trainable]
    buffers = dict(net.named_buffers())

    def unflat(theta):
        return {k: t.view(sh) for k, t, sh in zip(names, torch.split(theta, sizes), shapes)}

    class _Rows(torch.nn.Module):  # forward = weighted residual rows, for functional_call
        def __init__(self):
            super().__init__()
            self.net = net

        def forward(self, w, mu):
            return loss_fn.weighted_rows(self.net, w, mu)[0]

    rows_mod = _Rows()

    def point_rows(theta, w, mu):
        state = {f"net.{k}": v for k, v in unflat(theta).items()}
        state.update({f"net.{k}": v for k, v in buffers.items()})
        return torch.func.functional_call(rows_mod, state, (w[None], mu[None]))[0]

    def residual(theta):
        return torch.func.vmap(point_rows, in_dims=(None, 0, 0))(theta, Wb, MUb).reshape(-1)

    jac = torch.func.vmap(torch.func.jacrev(point_rows), in_dims=(None, 0, 0))
    theta = torch.cat([p.detach().reshape(-1) for _, p in trainable])
    with torch.no_grad():
        r = residual(theta)
    c_wd = m * optim.lm_weight_decay  # the weight term, in the sum of squares' units

    def objective(r, theta):
        return (float(r @ r) + c_wd * float(theta @ theta)) / m

    def gradient(J, r, theta):  # half the gradient of the sum of squares with the weight term
        return J.T @ r + c_wd * theta if c_wd else J.T @ r

    cost = objective(r, theta)
    before, lam, its, reason = float(r @ r) / m, 1e-3, 0, "max_iter reached"
    extra = 0  # steps taken with an iteration's Jacobian after its first (optim.lm_extra_steps)
    losses = [before]  # the loss after every accepted step (what a stopping rule would be judged by)
    for its in range(1, iterations + 1):  # noqa: B007 (its: the count of iterations, read after the loop)
        with torch.no_grad():
            J = jac(theta, Wb, MUb).reshape(len(r), -1)
            A = gram(J)
            g = gradient(J, r, theta)
            if c_wd:
                A = A + c_wd * torch.eye(len(theta), dtype=A.dtype, device=A.device)
            d = torch.diagonal(A).clamp_min(1e-12)
            while True:
                L, info = torch.linalg.cholesky_ex(A + lam * torch.diag(d))
                if int(info) == 0:
                    step = -torch.cholesky_solve(g[:, None], L)[:, 0]
                    r_new = residual(theta + step)
                    c_new = objective(r_new, theta + step)
                    if np.isfinite(c_new) and c_new < cost:
                        break
                lam *= 4.0
                if lam > 1e12:
                    break
        if lam > 1e12:
            reason = "no decrease at any damping"
            break
        rel = (cost - c_new) / cost
        theta, r, cost = theta + step, r_new, c_new
        losses.append(float(r @ r) / m)
        for _ in range(optim.lm_extra_steps):  # the same J and factor, the new residual (modified LM)
            with torch.no_grad():
                step = -torch.cholesky_solve(gradient(J, r, theta)[:, None], L)[:, 0]
                r_new = residual(theta + step)
                c_new = objective(r_new, theta + step)
            if not (np.isfinite(c_new) and c_new < cost):
                break
            rel = (cost - c_new) / cost
            theta, r, cost = theta + step, r_new, c_new
            losses.append(float(r @ r) / m)
            extra += 1
        lam = max(lam / 3.0, 1e-12)
        if rel < 1e-12:
            reason = "relative decrease below 1e-12"
            break
    with torch.no_grad():
        for (_, p), v in zip(trainable, torch.split(theta, sizes)):
            p.copy_(v.view(p.shape))
    return {
        "phase": "lm",
        "loss": float(r @ r) / m,
        "objective": cost,
        "weight_decay": optim.lm_weight_decay,
        "points": m,
        "loss_before": before,
        "iterations": its,
        "extra_steps": extra,
        "stop": reason,
        "damping": lam,
        "losses": losses,
        "seconds": time.perf_counter() - t0,
    }
