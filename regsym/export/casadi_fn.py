"""A PINN Solution's regulator and controller as CasADi Functions.

The network's forward pass with its second-order jet is rebuilt in CasADi MX with the
trained weights (dense products stay matrix operations), composed with the model's
generated reconstruction: ``regulator(w, mu) -> (pi, c)`` and
``controller(x, w, mu) -> u = c + K (x - pi)``. This is a second implementation of
``RegulatorNet.forward_jet``, checked against it by the export tests.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import InputError
from ..solution.pinn.arrays import NetworkArrays
from ..solution.protocol import Solution


def require_pinn(sol: Solution) -> None:
    """InputError unless ``sol`` is of a kind that is exported (a PINN Solution: Solution.exportable)."""
    if not sol.exportable:
        raise InputError(
            "export",
            sol.kind,
            "only PINN Solutions can be exported (a baseline's coefficients are valid on one orbit or disc only)",
        )


def exo_jet_function(sol: Solution) -> ca.Function:
    """exo_jet(w, mu) -> (s, ds): the generated exosystem field and (D s) s, renamed for export."""
    return _renamed(sol.gen.casadi("exo_jet"), "regsym_exo_jet")


def reconstruct_function(sol: Solution) -> ca.Function:
    """reconstruct(sig, d1, d2, w, mu) -> (pi, c), renamed for export."""
    return _renamed(sol.gen.casadi(f"{sol.formulation}_reconstruct"), "regsym_reconstruct")


def _renamed(f: ca.Function, name: str) -> ca.Function:
    sx = [ca.SX.sym(f.name_in(i), f.size1_in(i)) for i in range(f.n_in())]
    # f(*sx): one SX or a tuple of them, which casadi's stubs do not allow for
    return ca.Function(name, sx, f(*sx), f.name_in(), f.name_out())  # pyright: ignore[reportCallIssue, reportArgumentType]


def _network_mx(sol: Solution, w, mu, s, ds):
    net = NetworkArrays.from_arrays(sol.arrays)
    shift, scale = ca.DM(net.in_shift), ca.DM(net.in_scale)
    nw = w.shape[0]
    flags = net.input_log_flags()
    if any(flags):  # parameters that enter the network as their logarithm
        mu = ca.vertcat(*[ca.log(mu[i]) if flags[nw + i] else mu[i] for i in range(mu.shape[0])])
    x = (ca.vertcat(w, mu) - shift) / scale
    zeros = ca.MX.zeros(mu.shape[0], 1)
    x1 = ca.vertcat(s, zeros) / scale
    x2 = ca.vertcat(ds, zeros) / scale
    skip = None
    if net.skip is not None:
        S = ca.DM(net.skip)
        skip = (ca.mtimes(S, x), ca.mtimes(S, x1), ca.mtimes(S, x2))
    layers = net.layers
    for k, (W, b) in enumerate(layers):
        W = ca.DM(W)
        x, x1, x2 = ca.mtimes(W, x) + ca.DM(b), ca.mtimes(W, x1), ca.mtimes(W, x2)
        if k < len(layers) - 1:
            y = ca.tanh(x)
            dy = 1 - y * y
            x, x1, x2 = y, dy * x1, dy * x2 - 2 * y * dy * x1 * x1
    if skip is not None:
        x, x1, x2 = x + skip[0], x1 + skip[1], x2 + skip[2]
    off, osc = ca.DM(net.out_offset), ca.DM(net.out_scale)
    return off + osc * x, osc * x1, osc * x2


def regulator_functions(sol: Solution, K: np.ndarray):
    """(regulator, controller) CasADi Functions of a PINN Solution with gain K [m, n]."""
    require_pinn(sol)
    meta = sol.gen.meta
    w, mu = ca.MX.sym("w", len(meta["exo_states"])), ca.MX.sym("mu", len(meta["exo_params"]))
    x = ca.MX.sym("x", len(meta["states"]))
    s, ds = exo_jet_function(sol)(w, mu)
    sig, d1, d2 = _network_mx(sol, w, mu, s, ds)
    pi, c = reconstruct_function(sol)(sig, d1, d2, w, mu)
    regulator = ca.Function("regulator", [w, mu], [pi, c], ["w", "mu"], ["pi", "c"])
    u = c + ca.mtimes(ca.DM(K), x - pi)
    controller = ca.Function("controller", [x, w, mu], [u], ["x", "w", "mu"], ["u"])
    return regulator, controller
