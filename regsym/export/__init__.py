"""`regsym export`: a PINN Solution's regulator (w, mu) -> (pi, c) and controller
u = c + K (x - pi) as CasADi Functions (``casadi``), plain C (``c``) or
``torch.export`` programs (``torch``). K is the LQR gain of :mod:`regsym.closed_loop.simulate`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..closed_loop.simulate import lqr_gain
from ..errors import InputError, OptionError
from ..fsutil import write_tree_atomically
from ..solution.protocol import Solution
from .casadi_fn import regulator_functions, require_pinn

FORMATS = ("casadi", "c", "torch")


def export_files(sol: Solution, fmt: str, K: np.ndarray | None = None, precision: str = "float64") -> dict[str, bytes]:
    """The files of an export ({name: bytes}), without writing them. ``precision`` ("float64" or
    "float32") is the C network's arithmetic (``fmt`` "c" only)."""
    if fmt not in FORMATS:
        raise OptionError("format", fmt, f"choose one of {', '.join(FORMATS)}")
    require_pinn(sol)
    if precision != "float64" and fmt != "c":
        raise OptionError("precision", precision, "only the format c has a float32 network")
    for name, a in sol.arrays.items():  # C with nan/inf literals does not compile; nothing else works either
        a = np.asarray(a)
        if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
            raise InputError(
                "export",
                f"arrays: {name}",
                f"holds {int(a.size - np.isfinite(a).sum())} non-finite "
                "value(s): a Solution with NaN or inf weights is not exported",
            )
    K = lqr_gain(sol.gen).K if K is None else np.asarray(K, dtype=float)
    if not np.all(np.isfinite(K)):
        raise InputError("export", "gain", "the feedback gain K holds non-finite values")
    meta = sol.gen.meta
    info = {
        "model": sol.gen.name,
        "formulation": sol.formulation,
        "format": fmt,
        "generated_code_sha256": sol.gen.code_hash,
        "gain": K.tolist(),
        "w": meta["exo_states"],
        "mu": meta["exo_params"],
        "x": meta["states"],
        "u": meta["inputs"],
    }
    if fmt == "c":
        info["precision"] = precision
    files = {"export.json": (json.dumps(info, indent=1) + "\n").encode()}
    if fmt == "casadi":
        reg, ctl = regulator_functions(sol, K)
        files["regulator.casadi"] = reg.serialize().encode()
        files["controller.casadi"] = ctl.serialize().encode()
    elif fmt == "c":
        from .c_kernel import c_files

        files.update(c_files(sol, K, precision))
    else:
        from .torch_module import torch_files

        files.update(torch_files(sol, K))
    return files


def export(sol: Solution, out: Path, fmt: str, K: np.ndarray | None = None, precision: str = "float64") -> Path:
    """Write the export folder atomically; returns its path."""
    write_tree_atomically(Path(out), export_files(sol, fmt, K, precision), kind="export")
    return Path(out)
