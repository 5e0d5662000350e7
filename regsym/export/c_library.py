"""Build and call an exported C regulator from Python (ctypes), e.g. inside a simulation."""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np

from ..errors import InputError

LIBRARY = "libregsym_export.so"
DEFAULT_FLAGS = ("-O3", "-march=native")


def build_shared_library(folder: Path, cc: str | None = None, flags=DEFAULT_FLAGS) -> Path:
    """Compile ``folder/regsym_export.c`` into ``folder/libregsym_export.so``."""
    folder = Path(folder)
    src = folder / "regsym_export.c"
    if not src.is_file():
        raise InputError(folder, "regsym_export.c", "missing: not a C export folder (format c)")
    cc = cc or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise InputError(folder, "compiler", "no C compiler (cc or gcc) on PATH")
    out = folder / LIBRARY
    tmp = folder / f".{LIBRARY}.tmp"
    cmd = [cc, *flags, "-shared", "-fPIC", "-o", str(tmp), str(src), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise InputError(src, "compile", f"{' '.join(cmd)} failed:\n{proc.stderr.strip()[-2000:]}")
    tmp.replace(out)
    return out


class CRegulator:
    """The exported functions of a compiled folder, batched over numpy float64 rows."""

    def __init__(self, folder: Path, library: Path | None = None):
        folder = Path(folder)
        try:
            info = json.loads((folder / "export.json").read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(folder, "export.json", f"missing or unreadable ({exc})") from None
        self.info = info
        self.nw, self.nmu, self.n, self.m = (len(info[k]) for k in ("w", "mu", "x", "u"))
        path = Path(library) if library is not None else folder / LIBRARY
        if not path.is_file():
            path = build_shared_library(folder)
        self._lib = ctypes.CDLL(str(path.resolve()))
        dp = ctypes.POINTER(ctypes.c_double)
        self._lib.regsym_regulator_batch.argtypes = [ctypes.c_long, dp, dp, dp, dp]
        self._lib.regsym_regulator_batch.restype = ctypes.c_long
        self._lib.regsym_controller_batch.argtypes = [ctypes.c_long, dp, dp, dp, dp]
        self._lib.regsym_controller_batch.restype = ctypes.c_long
        self._dp = dp

    def _rows(self, a, width: int, name: str) -> np.ndarray:
        a = np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=np.float64)))
        if a.shape[-1] != width:
            raise InputError("C regulator", name, f"expected {width} columns, got shape {a.shape}")
        return a

    def _ptr(self, a: np.ndarray):
        return a.ctypes.data_as(self._dp)

    def regulator(self, w, mu):
        """(pi [B, n], c [B, m], number of rows with a non-finite output)."""
        w, mu = self._rows(w, self.nw, "w"), self._rows(mu, self.nmu, "mu")
        pi, c = np.empty((len(w), self.n)), np.empty((len(w), self.m))
        bad = self._lib.regsym_regulator_batch(len(w), self._ptr(w), self._ptr(mu), self._ptr(pi), self._ptr(c))
        return pi, c, int(bad)

    def controller(self, x, w, mu):
        """(u [B, m], number of rows with a non-finite output)."""
        x, w, mu = self._rows(x, self.n, "x"), self._rows(w, self.nw, "w"), self._rows(mu, self.nmu, "mu")
        u = np.empty((len(w), self.m))
        bad = self._lib.regsym_controller_batch(len(w), self._ptr(x), self._ptr(w), self._ptr(mu), self._ptr(u))
        return u, int(bad)


def c_feedforward(sol, folder: Path | None = None, precision: str = "float64"):
    """A PINN Solution's feedforward (w, mu) -> (pi, c) through its C export, for Python callers
    that evaluate a few points at a time (one sample costs the C call plus ctypes, instead of
    hundreds of small torch operations). Exports into ``folder`` (default: a new temporary
    folder), compiles, and returns a function of numpy or torch float64 rows giving torch tensors;
    a non-finite output is left in place (NaN), as the torch path does."""
    import tempfile

    import torch

    from . import export

    folder = Path(folder) if folder is not None else Path(tempfile.mkdtemp(prefix="regsym-c-"))
    lib = CRegulator(export(sol, folder / "export", "c", precision=precision))

    def ff(w, mu):
        pi, c, _ = lib.regulator(np.asarray(w, dtype=np.float64), np.asarray(mu, dtype=np.float64))
        return torch.from_numpy(pi), torch.from_numpy(c)

    ff.library = lib
    return ff
