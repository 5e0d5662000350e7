"""A PINN Solution's regulator and controller as self-contained ``torch.export`` programs.

``regulator.pt2`` maps (w [B, nw], mu [B, nmu]) to (pi [B, n], c [B, m]);
``controller.pt2`` maps (x [B, n], w, mu) to u [B, m]; the batch size B is dynamic.
They hold the trained weights, the exosystem jet and the generated reconstruction,
and need only torch to load: ``torch.export.load(path).module()(w, mu)``.
TorchScript is not used: it is deprecated in the torch version regsym pins.
"""

from __future__ import annotations

import copy
import io

import torch
from torch import nn

from ..solution.pinn.network import lie_jet
from ..solution.protocol import Solution


class RegulatorModule(nn.Module):
    def __init__(self, sol: Solution):
        super().__init__()
        # a PINN's (export() refuses any other Solution first: require_pinn)
        self.net = copy.deepcopy(sol.network()).to(torch.float64)  # pyright: ignore[reportAttributeAccessIssue]
        self._exo_jet = sol.gen.torch.exo_jet
        self._reconstruct = sol.gen.reconstruct_fn(sol.formulation)

    def forward(self, w, mu):
        """(pi, c) at w, mu: the network's jet along the exosystem through the generated reconstruction."""
        sig, d1, d2 = lie_jet(self.net, w, mu, self._exo_jet)
        return self._reconstruct(sig, d1, d2, w, mu)


class ControllerModule(nn.Module):
    def __init__(self, sol: Solution, K):
        super().__init__()
        self.regulator = RegulatorModule(sol)
        self.register_buffer("K", torch.as_tensor(K, dtype=torch.float64))

    def forward(self, x, w, mu):
        """u = c + (x - pi) K^T at x, w, mu."""
        pi, c = self.regulator(w, mu)
        return c + (x - pi) @ self.K.T


def exported_programs(sol: Solution, K):
    """(regulator, controller) as torch.export ExportedPrograms with a dynamic batch size."""
    meta = sol.gen.meta
    nw, nmu, n = len(meta["exo_states"]), len(meta["exo_params"]), len(meta["states"])
    batch = torch.export.Dim("batch", min=1)
    f64 = torch.float64
    w, mu, x = torch.zeros(4, nw, dtype=f64), torch.ones(4, nmu, dtype=f64), torch.zeros(4, n, dtype=f64)
    with torch.no_grad():
        reg = torch.export.export(RegulatorModule(sol).eval(), (w, mu), dynamic_shapes=({0: batch}, {0: batch}))
        ctl = torch.export.export(
            ControllerModule(sol, K).eval(), (x, w, mu), dynamic_shapes=({0: batch}, {0: batch}, {0: batch})
        )
    return reg, ctl


def torch_files(sol: Solution, K) -> dict[str, bytes]:
    """regulator.pt2 and controller.pt2: the exported programs saved with torch.export, as bytes."""
    files = {}
    for name, prog in zip(("regulator.pt2", "controller.pt2"), exported_programs(sol, K)):
        buf = io.BytesIO()
        torch.export.save(prog, buf)
        files[name] = buf.getvalue()
    return files
