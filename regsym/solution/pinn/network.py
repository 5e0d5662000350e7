"""The network n_xi(w, mu) -> sigma, with a forward pass that carries a second-order jet.

Inputs are scaled from the model's ranges (w by the domain radius, mu to [-1, 1], or log mu to
[-1, 1] for the parameters flagged in ``in_log``);
outputs are ``sigma = offset + scale * mlp(x)`` with offset and scale derived from
the trim and the linearised (degree-1 Taylor) steady state. ``forward_jet`` pushes
(x, x', x'') through every layer -- linear maps carry all three, tanh applies the
chain rule to second order -- which gives sigma, L_s sigma and L_s^2 sigma in one
pass when x' = dx/dt and x'' = d2x/dt2 along the exosystem flow.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class RegulatorNet(nn.Module):
    # the buffers __init__ registers, declared for type checkers (nn.Module's attribute lookup is
    # typed Tensor | Module); layers holds nn.Linear only
    in_shift: torch.Tensor
    in_scale: torch.Tensor
    out_offset: torch.Tensor
    out_scale: torch.Tensor
    in_log: torch.Tensor | None
    layers: Sequence[nn.Linear]
    skip: nn.Linear | None

    def __init__(
        self,
        n_in: int,
        n_out: int,
        hidden: list[int],
        *,
        in_shift,
        in_scale,
        out_offset,
        out_scale,
        skip_init=None,
        in_log=None,
        dtype=torch.float64,
    ):
        super().__init__()
        sizes = [n_in, *hidden, n_out]
        self.layers = nn.ModuleList(  # pyright: ignore[reportAttributeAccessIssue] (of nn.Linear, as declared)
            nn.Linear(a, b, dtype=dtype) for a, b in zip(sizes[:-1], sizes[1:])
        )
        # optional linear path from the scaled inputs, initialised at the linearised steady state
        self.skip = None
        if skip_init is not None:
            self.skip = nn.Linear(n_in, n_out, bias=False, dtype=dtype)
            with torch.no_grad():
                self.skip.weight.copy_(torch.as_tensor(skip_init, dtype=dtype))
        for name, v in (
            ("in_shift", in_shift),
            ("in_scale", in_scale),
            ("out_offset", out_offset),
            ("out_scale", out_scale),
        ):
            self.register_buffer(name, torch.as_tensor(v, dtype=dtype))
        # optional: 1 where an input enters as its logarithm (positive exosystem parameters only;
        # in_shift and in_scale are then in log units). Absent means none.
        flags = in_log is not None and any(float(v) for v in in_log)
        self.register_buffer("in_log", torch.as_tensor(in_log, dtype=dtype) if flags else None)

    def scale_inputs(self, w, mu):
        """The inputs [w, mu] scaled to about [-1, 1]: (x - in_shift) / in_scale, the flagged
        parameters taken as their logarithm first."""
        if self.in_log is not None:
            flag = self.in_log[w.shape[-1] :] > 0
            mu = torch.where(flag, torch.log(torch.where(flag, mu, torch.ones_like(mu))), mu)
        return (torch.cat([w, mu], dim=-1) - self.in_shift) / self.in_scale

    def forward(self, w, mu):
        """sigma at w, mu: the tanh layers (and the linear skip path) on the scaled inputs, then
        out_offset + out_scale * x."""
        x0 = x = self.scale_inputs(w, mu)
        for k, layer in enumerate(self.layers):
            x = layer(x)
            if k < len(self.layers) - 1:
                x = torch.tanh(x)
        if self.skip is not None:
            x = x + self.skip(x0)
        return self.out_offset + self.out_scale * x

    def forward_jet(self, w, mu, dw, ddw):
        """(sigma, d sigma/dt, d2 sigma/dt2) along a curve with w' = dw, w'' = ddw, mu constant."""
        x, x1, x2 = self.hidden_jet(w, mu, dw, ddw)
        last = self.layers[-1]
        x, x1, x2 = last(x), x1 @ last.weight.T, x2 @ last.weight.T
        if self.skip is not None:
            inputs = self._input_jet(w, mu, dw, ddw)
            x, x1, x2 = (v + self.skip(u) for v, u in zip((x, x1, x2), inputs))
        return self.out_offset + self.out_scale * x, self.out_scale * x1, self.out_scale * x2

    def _input_jet(self, w, mu, dw, ddw):
        zeros = torch.zeros_like(mu)
        return (
            self.scale_inputs(w, mu),
            torch.cat([dw, zeros], dim=-1) / self.in_scale,
            torch.cat([ddw, zeros], dim=-1) / self.in_scale,
        )

    def hidden_jet(self, w, mu, dw, ddw):
        """The last hidden layer's (value, first, second derivative) along the curve: linear maps
        carry all three, tanh applies the chain rule to second order."""
        x, x1, x2 = self._input_jet(w, mu, dw, ddw)
        for layer in self.layers[:-1]:
            x, x1, x2 = layer(x), x1 @ layer.weight.T, x2 @ layer.weight.T
            y = torch.tanh(x)
            dy = 1 - y * y
            x, x1, x2 = y, dy * x1, dy * x2 - 2 * y * dy * x1 * x1
        return x, x1, x2


def lie_jet(net: RegulatorNet, w, mu, exo_jet, method: str = "jet", step=None):
    """sigma, L_s sigma, L_s^2 sigma at (w, mu); ``exo_jet(w, mu) -> (s, (D s) s)`` is the
    generated exosystem jet (w' and w'' along the flow). In discrete time ``step(w, mu)`` is the
    exosystem's map w+ = s(w, mu) and the jet is (sigma(w), sigma(s(w)), 0): the unknown one step
    ahead where continuous time has its Lie derivative.

    method "jet": one forward pass carrying (w, s(w), Ds s) -- the default, fastest;
    method "jvp": nested torch.func.jvp along t of sigma(w(t)) with w(t) the quadratic
    curve w + t s + t^2/2 Ds s (a checked alternative: the two agree to round-off).
    """
    if step is not None:
        sig = net(w, mu)
        return sig, net(step(w, mu), mu), torch.zeros_like(sig)
    s, ds = exo_jet(w, mu)
    if method == "jet":
        return net.forward_jet(w, mu, s, ds)
    if method == "jvp":

        def g(t):
            return net(w + t[..., None] * s + 0.5 * (t * t)[..., None] * ds, mu)

        t0 = torch.zeros(w.shape[:-1], dtype=w.dtype, device=w.device)
        ones = torch.ones_like(t0)

        def dg(t):
            return torch.func.jvp(g, (t,), (ones,))[1]

        sig = net(w, mu)
        d1 = dg(t0)
        d2 = torch.func.jvp(dg, (t0,), (ones,))[1]
        return sig, d1, d2
    raise ValueError(f"unknown Lie-derivative method {method!r} (jet or jvp)")
