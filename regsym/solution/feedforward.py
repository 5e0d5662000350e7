"""What a closed loop tracks: a feedforward ``(w [B, nw], mu [B, nmu]) -> (pi [B, nx], c [B, nu])``,
float64 tensors, and where its tensors live.

:class:`Feedforward` declares what :func:`regsym.closed_loop.simulate.simulate` asks of one: ``row_aligned`` (row
b of the batch is its own orbit, one Solution per row: it is called on the whole batch), ``along``
(None, or P points per row at once: the RK4 stages of a chunk of steps) and ``to(device)``. A plain
function (a Solution's jet through the generated reconstruction, an exported C controller's) is one
through :func:`as_feedforward`. A Solution itself is evaluated where it is (numpy and CPU torch):
:func:`on_device` moves its values to the closed loop's device (``--device`` of simulate and grid).
"""

from __future__ import annotations

import abc
from collections.abc import Callable


class Feedforward(abc.ABC):
    """Base class: subclasses implement ``__call__`` and may override what is declared here."""

    row_aligned = False  # row b is orbit b: simulate() must call it on the whole batch
    # None, or a method along(W [B, P, nw], mu [B, nmu]) -> (pi [B, P, nx], c [B, P, nu])
    along: Callable[..., tuple] | None = None

    @abc.abstractmethod
    def __call__(self, w, mu) -> tuple:
        """(pi [B, nx], c [B, nu]) at w [B, nw], mu [B, nmu]."""

    def to(self, device) -> Feedforward:
        """This feedforward giving tensors on ``device``: by default evaluated on the CPU and its
        values moved (:func:`on_device`)."""
        import torch

        if torch.device(device).type == "cpu":
            return self
        return FunctionFeedforward(on_device(self, device), row_aligned=self.row_aligned)


class FunctionFeedforward(Feedforward):
    """A function ``fn(w, mu) -> (pi, c)`` as a Feedforward."""

    def __init__(self, fn, *, row_aligned: bool = False):
        self.fn = fn
        self.row_aligned = row_aligned

    def __call__(self, w, mu):
        return self.fn(w, mu)


def as_feedforward(ff) -> Feedforward:
    """``ff`` itself if it is a Feedforward, else the function ``ff`` as one (not row-aligned)."""
    return ff if isinstance(ff, Feedforward) else FunctionFeedforward(ff)


def on_device(fn, device):
    """``fn(w, mu) -> (pi, c)`` that computes on the CPU, called with and returning tensors on ``device``."""
    import torch

    device = torch.device(device)
    if device.type == "cpu":
        return fn

    def moved(w, mu):
        pi, c = fn(w.cpu(), mu.cpu())
        return pi.to(device), c.to(device)

    return moved


def feedforward_on(ff, device) -> Feedforward:
    """A feedforward whose tensors are on ``device``: a Fourier feedforward moved (its ``to``), any
    other one (a Solution's, evaluated per stage) wrapped by :func:`on_device`."""
    return as_feedforward(ff).to(device)
