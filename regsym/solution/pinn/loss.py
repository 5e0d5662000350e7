"""The training loss: the generated residual rows of the regulator equations at the network's jet,
weighted, and a penalty on the input bounds."""

from __future__ import annotations

import copy

import torch

from ...errors import InputError
from ...symbolic.generated import Generated
from .config import Loss as LossConfig
from .network import lie_jet


class Loss:
    """J = J_PDE + lambda J_BC on the generated rows, with the options of the ``loss`` section and
    the Lie derivatives by ``lie`` (optim.lie); its row weights on ``device`` (the training's)."""

    def __init__(
        self, gen: Generated, form: str, loss: LossConfig, lie: str = "jet", device: str | torch.device = "cpu"
    ):
        self.res = gen.residual_fn(form)
        self.exo_jet = gen.torch.exo_jet
        self.step = gen.torch.exo_field if gen.discrete else None  # discrete time: w+ = s(w, mu)
        self.kind = loss.kind
        self.lam = float(loss.lambda_bc)
        self.lie = lie
        self.row_scale = None
        rows = gen.formulation(form)["rows"]
        self.n_rows = len(rows)
        rw = loss.row_weights
        if rw is not None and len(rw) != len(rows):
            raise InputError(
                "config", "loss.row_weights", f"needs {len(rows)} weights (rows {', '.join(rows)}), got {len(rw)}"
            )
        self.device = device
        self.row_weights = None if rw is None else torch.tensor(rw, dtype=torch.float64, device=device)
        sigma_vars = gen.formulation(form)["sigma_vars"]
        self.bounds = [
            (k, lo, hi)
            for k, n in enumerate(sigma_vars)
            for b_name, (lo, hi) in gen.meta["input_bounds"].items()
            if b_name == n
        ]

    def reweighted(self, weights) -> Loss:
        """This loss with each row's weight multiplied by ``weights`` (one per row): the same rows,
        scaling and penalty otherwise."""
        other = copy.copy(self)
        w = torch.as_tensor(weights, dtype=torch.float64, device=self.device)
        other.row_weights = w if self.row_weights is None else self.row_weights * w
        return other

    def rows(self, net, w, mu):
        """(residual rows, sigma) of the network at w, mu: its jet through the generated residual."""
        sig, d1, d2 = lie_jet(net, w, mu, self.exo_jet, self.lie, self.step)
        return self.res(sig, d1, d2, w, mu), sig

    def rows_from_jet(self, sig, d1, d2, w, mu):
        """The weighted rows as a function of sigma, L_s sigma, L_s^2 sigma."""
        return self._weigh(self.res(sig, d1, d2, w, mu))

    def weighted_rows(self, net, w, mu):
        """The rows as the loss sees them: scaled by row_scaling, then by row_weights."""
        r, sig = self.rows(net, w, mu)
        return self._weigh(r), sig

    def _weigh(self, r):
        if self.row_scale is not None:
            r = r / self.row_scale
        if self.row_weights is not None:
            r = r * self.row_weights.to(dtype=r.dtype, device=r.device)
        return r

    def __call__(self, net, w, mu):
        r, sig = self.weighted_rows(net, w, mu)
        pde = r.abs().mean(dim=0).sum() if self.kind == "norm" else (r * r).sum(dim=1).mean()
        bc = torch.zeros((), dtype=w.dtype, device=w.device)
        for k, lo, hi in self.bounds:
            if hi is not None:
                bc = bc + torch.relu(sig[:, k] - hi).mean()
            if lo is not None:
                bc = bc + torch.relu(lo - sig[:, k]).mean()
        return pde + self.lam * bc, pde, bc
