"""Export a PINN Solution's regulator (w, mu) -> (pi, c) as a CasADi Function and as C.

The network's forward pass with its second-order jet is rebuilt in CasADi SX with the
trained weights, composed with the model's generated reconstruction, giving
``regulator(w, mu) -> (pi, c)`` and ``controller(x, w, mu) -> u = c + K (x - pi)``
with the LQR gain. CasADi's code generator writes the C (no dependency beyond libm).
"""
from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from .errors import InputError
from .fsutil import write_tree_atomically
from .sim import lqr_gain
from .solution import Solution


def _network_sx(sol: Solution, w, mu, s, ds):
    a = sol.arrays
    n_layers = len([k for k in a if k.startswith("net.layers.") and k.endswith(".weight")])
    shift, scale = ca.DM(a["net.in_shift"]), ca.DM(a["net.in_scale"])
    x = (ca.vertcat(w, mu) - shift) / scale
    zeros = ca.DM.zeros(mu.shape[0], 1)
    x1 = ca.vertcat(s, zeros) / scale
    x2 = ca.vertcat(ds, zeros) / scale
    skip = None
    if "net.skip.weight" in a:
        S = ca.DM(a["net.skip.weight"])
        skip = (ca.mtimes(S, x), ca.mtimes(S, x1), ca.mtimes(S, x2))
    for k in range(n_layers):
        W, b = ca.DM(a[f"net.layers.{k}.weight"]), ca.DM(a[f"net.layers.{k}.bias"])
        x, x1, x2 = ca.mtimes(W, x) + b, ca.mtimes(W, x1), ca.mtimes(W, x2)
        if k < n_layers - 1:
            y = ca.tanh(x)
            dy = 1 - y * y
            x, x1, x2 = y, dy * x1, dy * x2 - 2 * y * dy * x1 * x1
    if skip is not None:
        x, x1, x2 = x + skip[0], x1 + skip[1], x2 + skip[2]
    off, osc = ca.DM(a["net.out_offset"]), ca.DM(a["net.out_scale"])
    return off + osc * x, osc * x1, osc * x2


def regulator_functions(sol: Solution, K: np.ndarray | None = None):
    """(regulator, controller) CasADi Functions of a PINN Solution."""
    if sol.kind != "pinn":
        raise InputError("export", sol.kind, "only PINN Solutions can be exported yet "
                                             "(a baseline's coefficients are valid on one orbit or disc only)")
    gen = sol.gen
    nw, nmu = len(gen.meta["exo_states"]), len(gen.meta["exo_params"])
    n = len(gen.meta["states"])
    w, mu, x = ca.SX.sym("w", nw), ca.SX.sym("mu", nmu), ca.SX.sym("x", n)
    field = gen.casadi("exo_field")
    s = field(w, mu)
    ds = ca.jtimes(s, w, s)
    sig, d1, d2 = _network_sx(sol, w, mu, s, ds)
    pi, c = gen.casadi(f"{sol.formulation}_reconstruct")(sig, d1, d2, w, mu)
    regulator = ca.Function("regulator", [w, mu], [pi, c], ["w", "mu"], ["pi", "c"])
    if K is None:
        K = lqr_gain(gen).K
    u = c + ca.mtimes(ca.DM(K), x - pi)
    controller = ca.Function("controller", [x, w, mu], [u], ["x", "w", "mu"], ["u"])
    return regulator, controller


HEADER = """/* regsym export of {model}: regulator(w[{nw}], mu[{nmu}]) -> pi[{n}], c[{m}];
 * controller(x[{n}], w[{nw}], mu[{nmu}]) -> u[{m}] = c + K (x - pi).
 * CasADi calling convention: see regsym_export.c (casadi_* entry points) and example.c. */
"""

EXAMPLE = r"""#include <stdio.h>
/* Build: gcc -O3 -o example example.c regsym_export.c -lm */
typedef double casadi_real;
typedef long long int casadi_int;
int regulator(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int main(void) {
  double w[2] = {2.25, 0.0}, mu[1] = {0.75}, pi[64], c[16], work[100000];
  long long int iw[1000];
  const double* arg[2] = {w, mu};
  double* res[2] = {pi, c};
  regulator(arg, res, iw, work, 0);
  printf("pi[0..2] = %g %g %g, c[0] = %g\n", pi[0], pi[1], pi[2], c[0]);
  return 0;
}
"""


def export(sol: Solution, out: Path, fmt: str) -> Path:
    if fmt not in ("casadi", "c"):
        raise InputError("--format", fmt, "choose casadi or c (torch export is not built yet)")
    reg, ctl = regulator_functions(sol)
    files = {"regulator.casadi": reg.serialize().encode(), "controller.casadi": ctl.serialize().encode()}
    if fmt == "c":
        gen = ca.CodeGenerator("regsym_export.c", {"with_header": False})
        gen.add(reg)
        gen.add(ctl)
        meta = sol.gen.meta
        head = HEADER.format(model=sol.gen.name, nw=len(meta["exo_states"]), nmu=len(meta["exo_params"]),
                             n=len(meta["states"]), m=len(meta["inputs"]))
        files["regsym_export.c"] = (head + gen.dump()).encode()
        files["example.c"] = EXAMPLE.encode()
        files["Makefile"] = (b"CFLAGS ?= -O3 -march=native\n"
                             b"libregsym_export.so: regsym_export.c\n\t$(CC) $(CFLAGS) -shared -fPIC -o $@ $< -lm\n"
                             b"example: example.c regsym_export.c\n\t$(CC) $(CFLAGS) -o $@ $^ -lm\n")
    write_tree_atomically(Path(out), files)
    return Path(out)
