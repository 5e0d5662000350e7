"""The network n_xi(w, mu) -> sigma, with a forward pass that carries a second-order jet.

Inputs are scaled from the model's ranges (w by the domain radius, mu to [-1, 1]);
outputs are ``sigma = offset + scale * mlp(x)`` with offset and scale derived from
the trim and the linearised (degree-1 Taylor) steady state. ``forward_jet`` pushes
(x, x', x'') through every layer -- linear maps carry all three, tanh applies the
chain rule to second order -- which gives sigma, L_s sigma and L_s^2 sigma in one
pass when x' = dx/dt and x'' = d2x/dt2 along the exosystem flow.
"""
from __future__ import annotations

import torch
from torch import nn


class RegulatorNet(nn.Module):
    def __init__(self, n_in: int, n_out: int, hidden: list[int], *, in_shift, in_scale, out_offset, out_scale,
                 skip_init=None, dtype=torch.float64):
        super().__init__()
        sizes = [n_in, *hidden, n_out]
        self.layers = nn.ModuleList(nn.Linear(a, b, dtype=dtype) for a, b in zip(sizes[:-1], sizes[1:]))
        # optional linear path from the scaled inputs, initialised at the linearised steady state
        self.skip = None
        if skip_init is not None:
            self.skip = nn.Linear(n_in, n_out, bias=False, dtype=dtype)
            with torch.no_grad():
                self.skip.weight.copy_(torch.as_tensor(skip_init, dtype=dtype))
        for name, v in (("in_shift", in_shift), ("in_scale", in_scale),
                        ("out_offset", out_offset), ("out_scale", out_scale)):
            self.register_buffer(name, torch.as_tensor(v, dtype=dtype))

    def scale_inputs(self, w, mu):
        return (torch.cat([w, mu], dim=-1) - self.in_shift) / self.in_scale

    def forward(self, w, mu):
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
        return (self.scale_inputs(w, mu), torch.cat([dw, zeros], dim=-1) / self.in_scale,
                torch.cat([ddw, zeros], dim=-1) / self.in_scale)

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


class StagedNet(nn.Module):
    """A frozen network plus a trainable correction: sigma = base(w, mu) + correction(w, mu).

    The multi-stage training fits each new stage to what the previous stages left; afterwards
    :func:`merge_stages` folds the sum into one :class:`RegulatorNet`, so a trained Solution is
    always one plain network."""

    def __init__(self, base: RegulatorNet, correction: RegulatorNet):
        super().__init__()
        self.base, self.correction = base, correction
        for p in self.base.parameters():
            p.requires_grad_(False)

    def forward(self, w, mu):
        return self.base(w, mu) + self.correction(w, mu)

    def forward_jet(self, w, mu, dw, ddw):
        a = self.base.forward_jet(w, mu, dw, ddw)
        b = self.correction.forward_jet(w, mu, dw, ddw)
        return tuple(x + y for x, y in zip(a, b))


def merge_stages(base: RegulatorNet, corr: RegulatorNet) -> RegulatorNet:
    """One RegulatorNet equal to base + corr (same depth and input scaling): hidden layers side by
    side (block-diagonal weights), the output layer summing both, offsets and scales folded in."""
    if len(base.layers) != len(corr.layers):
        raise ValueError("stages must have the same depth to be merged")
    if not (torch.equal(base.in_shift, corr.in_shift) and torch.equal(base.in_scale, corr.in_scale)):
        raise ValueError("stages must share the input scaling to be merged")
    dt = base.in_shift.dtype
    hidden = [a.out_features + b.out_features for a, b in zip(base.layers[:-1], corr.layers[:-1])]
    ratio = corr.out_scale / base.out_scale                       # corr's output in base's units
    skip = None
    if base.skip is not None or corr.skip is not None:
        skip = torch.zeros(base.layers[-1].out_features, base.layers[0].in_features, dtype=dt)
        if base.skip is not None:
            skip += base.skip.weight.detach()
        if corr.skip is not None:
            skip += ratio[:, None] * corr.skip.weight.detach()
    out = RegulatorNet(base.layers[0].in_features, base.layers[-1].out_features, hidden,
                       in_shift=base.in_shift, in_scale=base.in_scale,
                       out_offset=base.out_offset + corr.out_offset, out_scale=base.out_scale,
                       skip_init=skip, dtype=dt)
    n = len(base.layers)
    with torch.no_grad():
        for k, (L, A, B) in enumerate(zip(out.layers, base.layers, corr.layers)):
            a_out, b_out = A.out_features, B.out_features
            L.weight.zero_()
            if k == 0:
                L.weight[:a_out] = A.weight
                L.weight[a_out:] = B.weight
            elif k < n - 1:
                a_in = A.in_features
                L.weight[:a_out, :a_in] = A.weight
                L.weight[a_out:, a_in:] = B.weight
            else:
                a_in = A.in_features
                L.weight[:, :a_in] = A.weight
                L.weight[:, a_in:] = ratio[:, None] * B.weight
            L.bias.copy_(torch.cat([A.bias, B.bias]) if k < n - 1 else A.bias + ratio * B.bias)
    return out


def lie_jet(net: RegulatorNet, w, mu, exo_jet, method: str = "jet"):
    """sigma, L_s sigma, L_s^2 sigma at (w, mu); ``exo_jet(w, mu) -> (s, (D s) s)`` is the
    generated exosystem jet (w' and w'' along the flow).

    method "jet": one forward pass carrying (w, s(w), Ds s) -- the default, fastest;
    method "jvp": nested torch.func.jvp along t of sigma(w(t)) with w(t) the quadratic
    curve w + t s + t^2/2 Ds s (a checked alternative: the two agree to round-off).
    """
    s, ds = exo_jet(w, mu)
    if method == "jet":
        return net.forward_jet(w, mu, s, ds)
    if method == "jvp":
        def g(t):
            return net(w + t[..., None] * s + 0.5 * (t * t)[..., None] * ds, mu)

        t0 = torch.zeros(w.shape[:-1], dtype=w.dtype)
        ones = torch.ones_like(t0)

        def dg(t):
            return torch.func.jvp(g, (t,), (ones,))[1]

        sig = net(w, mu)
        d1 = dg(t0)
        d2 = torch.func.jvp(dg, (t0,), (ones,))[1]
        return sig, d1, d2
    raise ValueError(f"unknown Lie-derivative method {method!r} (jet or jvp)")
