"""Random-feature training: one wide tanh layer fixed at random, the output layer solved by
Gauss-Newton least squares on the residual rows.

The network is the ordinary :class:`RegulatorNet` with one hidden layer; only its output
layer is trained. Every row is then a function of sigma, L_s sigma and L_s^2 sigma, each of
them linear in the output weights, so the Jacobian of the rows is exact and cheap
(the rows' derivatives by sigma and its Lie derivatives, times the features' jet) and each
Gauss-Newton step is one rank-revealing least-squares solve. On smooth steady states this
converges in a few steps to round-off residuals (the random feature method / physics-informed
extreme learning machine). It has no capacity to spare for sharp features: the trainer keeps
it only where the validation says it is accurate (see ``optim.method`` in config.py).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from ...errors import NumericalError
from .config import Optim
from .network import RegulatorNet, lie_jet


def default_width(n_out: int) -> int:
    """Features for n_out network outputs: about 4000 output weights in all (the least-squares
    cost grows with their square), between 300 and 1500 features."""
    return int(min(1500, max(300, round(4000 / max(n_out, 1)))))


def randomize_hidden_layer(net: RegulatorNet, scale: float, seed: int) -> None:
    """Draw the hidden layer: weights N(0, scale^2), biases U(-scale, scale) on the scaled
    inputs (in [-1, 1]); zero output layer; only the output layer stays trainable."""
    if len(net.layers) != 2:
        raise ValueError("random features need exactly one hidden layer")
    g = torch.Generator().manual_seed(seed)  # the CPU's on every device (the same features), then moved
    first, last = net.layers
    with torch.no_grad():
        weight = torch.randn(first.weight.shape, generator=g, dtype=torch.float64) * scale
        bias = (torch.rand(first.bias.shape, generator=g, dtype=torch.float64) * 2 - 1) * scale
        first.weight.copy_(weight.to(first.weight.device))
        first.bias.copy_(bias.to(first.bias.device))
        last.weight.zero_()
        last.bias.zero_()
    for p in first.parameters():
        p.requires_grad_(False)
    if net.skip is not None:
        net.skip.weight.requires_grad_(False)


# a full Gauss-Newton step whose residual differs from the linearisation's prediction by at most this
# share of the residual before it was taken on rows affine in the output layer: the fit is done
LINEAR_RTOL = 1e-10


def scaled_lstsq(J, b, rcond: float = 1e-13, drop: float = 1e-12):
    """x minimising |J_s y - b|^2 + delta^2 |y|^2, x = D y ([m, n], [m] -> [n]): J_s is J with its
    columns scaled to unit norm (D the scaling), the columns of norm at most ``drop`` times the
    largest left out (x = 0 there), and delta = ``rcond`` |J_s|_F (the Frobenius norm, sqrt of the
    columns kept, at least J_s's largest singular value).

    A Tikhonov-damped least squares, by one Householder QR of [[J_s, b], [delta I, 0]] (its R
    only: R's last column holds Q^T b), and a triangular solve, on any device. Singular values s of
    J_s well above delta are solved as by the SVD; those below it are damped (filter s^2 / (s^2 +
    delta^2)), where the truncated SVD dropped them at rcond times the largest. No rank is decided:
    gelsy's pivoted QR decided the features' rank differently from run to run with 2 threads
    (docs/pinn.md), and the SVD that replaced it (gelsd) costs 2 to 4 times the QR: one helicopter
    features fit (3 to 4 solves of 8742 x 4002) took 72-92 s by gelsd, 22 s by the QR."""
    norms = torch.linalg.norm(J, dim=0)
    # the columns left out are zeroed, not removed (fixed shapes, no copy to the host): a zero column
    # under the damping solves to 0
    scale = torch.where(norms > drop * norms.max(), 1 / norms, torch.zeros_like(norms))
    n = len(norms)
    # at least rcond: where no column acts (J = 0) every column solves to 0, not 0 / 0
    damping = torch.eye(n, dtype=J.dtype, device=J.device) * (rcond * (scale > 0).sum().clamp_min(1).sqrt())
    top = torch.cat([J * scale, b.reshape(-1, 1)], dim=1)
    bottom = torch.cat([damping, torch.zeros((n, 1), dtype=J.dtype, device=J.device)], dim=1)
    R = torch.linalg.qr(torch.cat([top, bottom]), mode="r").R
    return torch.linalg.solve_triangular(R[:n, :n], R[:n, n:], upper=True)[:, 0] * scale


def _feature_jet(net: RegulatorNet, loss_fn, w, mu):
    """(phi, L_s phi, L_s^2 phi) of the hidden units plus a constant unit (the output bias); in
    discrete time (phi(w), phi(s(w)), 0), the constant unit one step ahead still 1."""
    if loss_fn.step is not None:
        zeros = torch.zeros_like(w)
        phi = net.hidden_jet(w, mu, zeros, zeros)[0]
        ahead = net.hidden_jet(loss_fn.step(w, mu), mu, zeros, zeros)[0]
        one = torch.ones_like(phi[:, :1])
        return torch.cat([phi, one], dim=1), torch.cat([ahead, one], dim=1), torch.cat([0 * phi, 0 * one], dim=1)
    phi, phi1, phi2 = net.hidden_jet(w, mu, *loss_fn.exo_jet(w, mu))
    one = torch.ones_like(phi[:, :1])
    return (torch.cat([phi, one], dim=1), torch.cat([phi1, 0 * one], dim=1), torch.cat([phi2, 0 * one], dim=1))


def fit_output_layer(net: RegulatorNet, loss_fn, W, MU, optim: Optim, t0: float) -> dict:
    """Gauss-Newton (at most ``optim.feature_iterations`` steps) on the output layer of a
    one-hidden-layer ``net``, in place; returns the history entry (a training phase's signature,
    see train.py). Each step solves
    min |J d + r| by a damped least squares (:func:`scaled_lstsq`: columns scaled to unit norm,
    singular values below 1e-13 of the scaled matrix's Frobenius norm damped). The features'
    columns are nearly dependent, and the pivoted QR of gelsy decided their rank differently from
    run to run with 2 threads: on poly_cascade its steps then did not lower even the linearised
    residual (the fit stalled at loss 5e-5 or 2e-9 in different runs; the SVD: 4e-14 every time),
    and on the pendulum it took 4 to 9 steps to the loss the SVD reaches in 2; the damped QR
    decides no rank and takes the SVD's steps. A step that raises the loss
    is kept once if the next full step from it ends below the start (a watchdog: the first
    linearisation about the trim may overshoot and still lead straight to the solution);
    otherwise, and afterwards, each step is backtracked until the loss decreases. The fit stops
    when full steps no longer gain 4x far below the start (converged) or a step gains less than
    20 % (stalled: on the helicopter the features' capacity ends near loss 1e-5, and each further
    least-squares solve costs seconds for nothing), or after a full step whose residual is the one its
    linearisation predicted (to LINEAR_RTOL of the residual before it: rows affine in the output
    layer, as a linear plant's are, so that step was the least-squares minimum; linear_mimo's fit
    took 2 solves for 1). The entry records the loss of every step and why it stopped."""
    iterations = optim.feature_iterations
    last = net.layers[1]
    n_out, n_feat = last.weight.shape
    m = len(W)
    with torch.no_grad():
        phi = _feature_jet(net, loss_fn, W, MU)  # 3 x [N, M+1]

    def theta_of():
        return torch.cat([last.weight, last.bias[:, None]], dim=1)  # [n_out, M+1]

    def put(theta):
        with torch.no_grad():
            last.weight.copy_(theta[:, :-1])
            last.bias.copy_(theta[:, -1])

    def rows_at(theta):
        with torch.no_grad():
            put(theta)
            return loss_fn.weighted_rows(net, W, MU)[0]

    def rows_of_jet(sig, d1, d2, w, mu):
        return loss_fn.rows_from_jet(sig[None], d1[None], d2[None], w[None], mu[None])[0]

    d_jet = torch.func.vmap(torch.func.jacrev(rows_of_jet, argnums=(0, 1, 2)))

    def gauss_newton_step(theta, r):
        """The least-squares step d at theta (residual r): min |J d + r|; and J d + r, the residual
        the linearisation predicts at theta + d."""
        with torch.no_grad():
            put(theta)
            sig, d1, d2 = lie_jet(net, W, MU, loss_fn.exo_jet, "jet", loss_fn.step)
        A = d_jet(sig, d1, d2, W, MU)  # 3 x [N, rows, n_out]
        with torch.no_grad():
            terms = [torch.einsum("pik,k,pj->pikj", a, net.out_scale, f) for a, f in zip(A, phi)]
            J = terms[0]
            for t in terms[1:]:  # summed in this order, as sum() did
                J = J + t
            J = J.reshape(r.numel(), n_out * (n_feat + 1))
            # columns that do not act on the rows (e.g. the constant unit of an unknown that enters only
            # through its Lie derivatives) stay out: scaled to unit norm, their round-off would be blown up
            d = scaled_lstsq(J, -r.reshape(-1), rcond=1e-13, drop=1e-12)
            return d.reshape(n_out, n_feat + 1), (J @ d + r.reshape(-1)).reshape(r.shape)

    def loss_of(r):
        return float(r.pow(2).sum()) / m

    theta = theta_of().detach().clone()
    r = rows_at(theta)
    cost = loss_of(r)
    if not np.isfinite(cost):
        raise NumericalError("random-feature fit: the residual of the starting network is not finite")
    before, reason, its = cost, "max_iter reached", 0
    losses = [cost]
    watchdog = True  # once: a full step that raises the loss is kept if the next full step recovers
    for its in range(1, iterations + 1):  # noqa: B007 (its: the count of iterations, read after the loop)
        step, predicted = gauss_newton_step(theta, r)
        r_new = rows_at(theta + step)
        c_new, alpha = loss_of(r_new), 1.0
        # rows affine in the output layer along the step (a linear plant): the step is the least-squares
        # minimum itself, and a further solve would only confirm it
        linear = bool(torch.linalg.norm(r_new - predicted) <= LINEAR_RTOL * torch.linalg.norm(r))
        if not c_new < cost and watchdog and np.isfinite(c_new):
            watchdog = False  # the linearisation overshoots: look one full step further before damping
            step2, _ = gauss_newton_step(theta + step, r_new)
            r2 = rows_at(theta + step + step2)
            if loss_of(r2) < cost:
                losses.append(c_new)  # the overshooting step's loss, already evaluated
                theta, r_new, c_new = theta + step, r2, loss_of(r2)
                step, linear = step2, False
        while not (np.isfinite(c_new) and c_new < cost):  # backtracking along the step
            alpha /= 4
            if alpha < 1e-4:
                break
            r_new = rows_at(theta + alpha * step)
            c_new = loss_of(r_new)
        if not (np.isfinite(c_new) and c_new < cost):
            reason = "no decrease along the Gauss-Newton step"
            break
        theta, r, prev, cost = theta + alpha * step, r_new, cost, c_new
        losses.append(cost)
        if alpha == 1.0 and linear:
            reason = "converged (the rows are linear in the output layer: one least-squares solve)"
            break
        if alpha == 1.0 and cost > 0.25 * prev and cost < 1e-6 * before:
            reason = "converged"  # full steps no longer gain much, far below the start: round-off or capacity
            break
        if cost > 0.8 * prev:
            reason = "stalled"  # a step gained less than 20 %: the features' capacity, not the solver
            break
    put(theta)
    return {
        "phase": "features",
        "loss": cost,
        "loss_before": before,
        "points": m,
        "features": n_feat,
        "iterations": its,
        "stop": reason,
        "losses": losses,
        "seconds": time.perf_counter() - t0,
    }
