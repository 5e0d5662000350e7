"""The Solution protocol: (w, mu) -> full steady state, whichever solver made it.

A Solution supplies the jet of its unknowns (sigma, L_s sigma, L_s^2 sigma) at
points (w, mu) and says where it is valid; :func:`steady_state` turns that into
every state and input by name through the model's generated reconstruction,
plus feasibility against the input bounds. On disk a Solution is a folder:

* ``solution.json`` -- kind, model, formulation, hash of the generated code,
  config, versions, metrics, solve statistics;
* ``arrays.npz`` -- its coefficients or weights.

:func:`load_solution` refuses a missing, truncated or mismatched folder.
"""
from __future__ import annotations

import abc
import io
import zipfile
import json
import platform
from dataclasses import dataclass, field
from typing import ClassVar
from pathlib import Path

import numpy as np
import torch

from . import __version__
from .errors import InputError
from .fsutil import write_tree_atomically
from .generated import Generated, load_generated
from .steady import feasible_inputs

SOLUTION_JSON = "solution.json"
ARRAYS = "arrays.npz"
_KINDS: dict = {}


def register(kind: str):
    """Class decorator: make a Solution class loadable by its kind."""
    def deco(cls):
        cls.kind = kind
        _KINDS[kind] = cls
        return cls
    return deco


@dataclass
class Solution(abc.ABC):
    """Base class. Subclasses implement :meth:`jet` and :meth:`valid`."""

    gen: Generated
    formulation: str
    arrays: dict
    config: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    kind = "abstract"
    required_arrays: ClassVar[tuple] = ()    # a class constant, not a field (else every instance gets ())

    def check_arrays(self, where) -> None:
        for k in self.required_arrays:
            if k not in self.arrays:
                raise InputError(where, ARRAYS, f"lacks array {k!r}: truncated or not a {self.kind} Solution")

    @abc.abstractmethod
    def jet(self, w: np.ndarray, mu: np.ndarray):
        """(sigma, d1, d2), each [N, k] float64, at points w [N, nw], mu [N, nmu]."""

    @abc.abstractmethod
    def valid(self, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """[N] bool: inside the region this Solution is valid for."""

    def in_domain(self, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """[N] bool: inside the region the Solution was computed for (comparisons use this; ``valid``
        may be stricter, e.g. a PINN's measured error above its tolerance)."""
        return self.valid(w, mu)

    def error_estimate(self, w: np.ndarray, mu: np.ndarray) -> np.ndarray | None:
        """[N] estimated max error over states and inputs (nan: unknown), or None where the
        Solution carries no measured error (a baseline's accuracy is its solver tolerance)."""
        return None

    def invalid_reason(self, w: np.ndarray, mu: np.ndarray) -> list[str]:
        """Per point, why it is not valid ('' where it is)."""
        ok = self.valid(np.atleast_2d(w), np.atleast_2d(mu))
        return ["" if v else f"outside the region this {self.kind} Solution is valid for ({self.describe_validity()})"
                for v in ok]

    def describe_validity(self) -> str:
        return ""

    def extra_files(self) -> dict:
        """Further files of the folder ({name: bytes}), e.g. a training history."""
        return {}

    # --- on disk -------------------------------------------------------------------
    def save(self, folder: Path) -> Path:
        folder = Path(folder)
        buf = io.BytesIO()
        np.savez(buf, **self.arrays)
        meta = {
            "kind": self.kind, "model": self.gen.name, "formulation": self.formulation,
            "code_hash": self.gen.code_hash, "config": self.config, "metrics": self.metrics,
            "stats": self.stats, "validity": self.describe_validity(),
            "versions": {"regsym": __version__, "torch": torch.__version__, "numpy": np.__version__,
                         "python": platform.python_version()},
        }
        files = {SOLUTION_JSON: (json.dumps(_jsonable(meta), indent=2, sort_keys=True) + "\n").encode(),
                 ARRAYS: buf.getvalue(), **self.extra_files()}
        write_tree_atomically(folder, files)
        return folder


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def load_solution(folder: str | Path) -> Solution:
    folder = Path(folder)
    meta_path = folder / SOLUTION_JSON
    if not folder.is_dir():
        raise InputError(folder, "folder", "no such Solution folder")
    if not meta_path.is_file():
        raise InputError(folder, SOLUTION_JSON, "missing: not a Solution folder")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(meta_path, "json", f"truncated or invalid ({exc})") from None
    for key in ("kind", "model", "formulation", "code_hash"):
        if key not in meta:
            raise InputError(meta_path, key, "missing")
    cls = _KINDS.get(meta["kind"])
    if cls is None:
        _import_solvers()
        cls = _KINDS.get(meta["kind"])
    if cls is None:
        raise InputError(meta_path, "kind", f"unknown Solution kind {meta['kind']!r}")
    gen = load_generated(meta["model"])
    if gen.code_hash != meta["code_hash"]:
        raise InputError(meta_path, "code_hash", f"the generated code of {meta['model']} changed since this "
                                                 "Solution was made; solve again")
    try:
        with np.load(folder / ARRAYS) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(folder / ARRAYS, "arrays", f"missing or truncated ({exc})") from None
    sol = cls(gen=gen, formulation=meta["formulation"], arrays=arrays, config=meta.get("config", {}),
              metrics=meta.get("metrics", {}), stats=meta.get("stats", {}))
    sol.check_arrays(meta_path)
    return sol


def _import_solvers():
    from .baseline import disc, orbit, taylor  # noqa: F401  (registers their kinds)
    from .pinn import solution  # noqa: F401


def apply_to_jet(sol: Solution, fn, w, mu):
    """A generated function of (sigma, d1, d2, w, mu) applied to the Solution's jet at (w, mu)
    [N, nw], [N, nmu] (numpy or torch); returns torch float64 tensors, no autograd."""
    T = lambda a: torch.as_tensor(np.asarray(a, dtype=float))  # noqa: E731
    w, mu = T(np.atleast_2d(w)), T(np.atleast_2d(mu))
    sig, d1, d2 = sol.jet(w.numpy(), mu.numpy())
    with torch.no_grad():
        return fn(T(sig), T(d1), T(d2), w, mu)


def steady_state(sol: Solution, w, mu) -> dict:
    """Every state and input by name at points (w, mu), with 'valid' and 'feasible' [N]."""
    w = np.atleast_2d(np.asarray(w, dtype=float))
    mu = np.atleast_2d(np.asarray(mu, dtype=float))
    pi, c = apply_to_jet(sol, sol.gen.reconstruct_fn(sol.formulation), w, mu)
    pi, c = pi.numpy(), c.numpy()
    meta = sol.gen.meta
    out = {n: w[:, k] for k, n in enumerate(meta["exo_states"])}
    out.update({n: mu[:, k] for k, n in enumerate(meta["exo_params"])})
    out.update({n: pi[:, k] for k, n in enumerate(meta["states"])})
    out.update({n: c[:, k] for k, n in enumerate(meta["inputs"])})
    out["valid"] = sol.valid(w, mu)
    out["feasible"] = feasible_inputs(sol.gen, c) & np.all(np.isfinite(pi), axis=-1)
    return out


def residual(sol: Solution, w, mu) -> np.ndarray:
    """Residual rows [N, r] of the Solution's own formulation at (w, mu)."""
    return apply_to_jet(sol, sol.gen.residual_fn(sol.formulation), w, mu).numpy()
