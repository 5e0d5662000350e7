"""A trained network's data as NumPy arrays, and its forward pass with the Lie jet in NumPy.

What reads a PINN Solution's weights goes through :class:`NetworkArrays`: the torch network
(:mod:`.network`), the exports (torch, CasADi, C), and evaluation without torch (``regsym eval``
starts in a fraction of torch's import time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PREFIX = "net."  # a PINN Solution stores its network as arrays named PREFIX + the RegulatorNet's state_dict key


def layer_keys(k: int) -> tuple[str, str]:
    """The array names of layer k's weight and bias in a PINN Solution's arrays."""
    return f"{PREFIX}layers.{k}.weight", f"{PREFIX}layers.{k}.bias"


def layer_count(arrays) -> int:
    """How many layers a PINN Solution's arrays hold: the weights of layers 0, 1, .. present."""
    n = 0
    while layer_keys(n)[0] in arrays:
        n += 1
    return n


@dataclass(frozen=True)
class NetworkArrays:
    """A RegulatorNet's data, read from a PINN Solution's arrays (float64 numpy: exact for either
    stored dtype): what the network and its exports (torch, CasADi, C) read the stored names
    through. The net is ``sigma = out_offset + out_scale * (mlp(x) + skip x)`` on the scaled
    inputs ``x = (cat(w, mu') - in_shift) / in_scale``, mu' the logarithm of the mu flagged 1 in
    ``in_log``; ``mlp`` the ``layers`` [(W [out, in], b [out]), ...] in order, tanh after all but
    the last. ``skip`` [n_out, n_in] and ``in_log`` [n_in] are None where the network has none."""

    layers: list[tuple[np.ndarray, np.ndarray]]
    in_shift: np.ndarray
    in_scale: np.ndarray
    out_offset: np.ndarray
    out_scale: np.ndarray
    skip: np.ndarray | None = None
    in_log: np.ndarray | None = None

    @classmethod
    def from_arrays(cls, arrays) -> NetworkArrays:
        """The network of a PINN Solution's ``arrays`` (KeyError naming a missing array)."""

        def f64(name):
            return np.asarray(arrays[PREFIX + name], dtype=float)

        def optional(name):
            return f64(name) if PREFIX + name in arrays else None

        layers = []
        for k in range(layer_count(arrays)):
            weight, bias = layer_keys(k)
            layers.append((np.asarray(arrays[weight], dtype=float), np.asarray(arrays[bias], dtype=float)))
        return cls(
            layers=layers,
            in_shift=f64("in_shift"),
            in_scale=f64("in_scale"),
            out_offset=f64("out_offset"),
            out_scale=f64("out_scale"),
            skip=optional("skip.weight"),
            in_log=optional("in_log"),
        )

    @property
    def n_in(self) -> int:
        """Inputs of the first layer: nw + nmu."""
        return self.layers[0][0].shape[1]

    @property
    def n_out(self) -> int:
        """Outputs of the last layer: the formulation's unknowns sigma."""
        return self.layers[-1][0].shape[0]

    @property
    def hidden(self) -> list[int]:
        """The hidden layers' widths."""
        return [W.shape[0] for W, _ in self.layers[:-1]]

    def astype(self, dtype) -> NetworkArrays:
        """The same network with every array in ``dtype``."""

        def cast(a):
            return None if a is None else a.astype(dtype)

        return NetworkArrays(
            layers=[(W.astype(dtype), b.astype(dtype)) for W, b in self.layers],
            in_shift=self.in_shift.astype(dtype),
            in_scale=self.in_scale.astype(dtype),
            out_offset=self.out_offset.astype(dtype),
            out_scale=self.out_scale.astype(dtype),
            skip=cast(self.skip),
            in_log=cast(self.in_log),
        )

    def input_log_flags(self) -> list[int]:
        """[n_in] 0/1: which inputs enter as their logarithm (all 0 for a network without ``in_log``)."""
        return [0] * self.n_in if self.in_log is None else [int(v) for v in self.in_log]

    def forward_jet(self, w, mu, dw, ddw, dtype: np.dtype | type = np.float64):
        """(sigma, d sigma/dt, d2 sigma/dt2) [N, n_out] along a curve with w' = dw, w'' = ddw, mu
        constant, in NumPy, in ``dtype`` (the network's: float32 or float64): the network's forward
        pass carrying the jet as :meth:`RegulatorNet.forward_jet` does (linear maps carry all
        three, tanh the chain rule to second order), for the callers that evaluate a trained
        network without importing torch."""
        dtype = np.dtype(dtype)
        net = self if self.in_shift.dtype == dtype else self.astype(dtype)  # cast once: see PINNSolution
        w, mu, dw, ddw = (np.asarray(a, dtype=dtype) for a in (w, mu, dw, ddw))
        nw = w.shape[-1]
        if net.in_log is not None and np.any(net.in_log[nw:] > 0):
            flag = net.in_log[nw:] > 0
            mu = np.where(flag, np.log(np.where(flag, mu, 1)), mu)
        zeros = np.zeros_like(mu)
        x0 = (np.concatenate([w, mu], axis=-1) - net.in_shift) / net.in_scale
        x01 = np.concatenate([dw, zeros], axis=-1) / net.in_scale
        x02 = np.concatenate([ddw, zeros], axis=-1) / net.in_scale
        x, x1, x2 = x0, x01, x02
        for W, b in net.layers[:-1]:
            z, z1, z2 = x @ W.T + b, x1 @ W.T, x2 @ W.T
            y = np.tanh(z)
            dy = 1 - y * y
            x, x1, x2 = y, dy * z1, dy * z2 - 2 * y * dy * z1 * z1
        W, b = net.layers[-1]
        x, x1, x2 = x @ W.T + b, x1 @ W.T, x2 @ W.T
        if net.skip is not None:
            x, x1, x2 = x + x0 @ net.skip.T, x1 + x01 @ net.skip.T, x2 + x02 @ net.skip.T
        return net.out_offset + net.out_scale * x, net.out_scale * x1, net.out_scale * x2
