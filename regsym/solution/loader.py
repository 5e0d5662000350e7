"""Loading a Solution folder: :func:`load_solution` for every kind regsym writes.

The kinds (the baselines' and the PINN's Solution classes) import :mod:`regsym.solution.protocol` for
the base class; this module imports the kind a folder names, and that kind only (``KIND_MODULES``),
so that the protocol never imports a solver and loading a PINN imports neither torch nor CasADi.

:func:`load_solution` refuses a missing, truncated, modified or mismatched folder: a file whose
digest differs from what ``solution.json`` records (a flipped byte, an ``arrays.npz`` copied from
another Solution), arrays whose names, shapes or dtypes do not fit the model's generated manifest
and the Solution's own metadata (each kind's :meth:`~regsym.solution.protocol.Solution.check_layout`), or
non-finite numbers. A folder without the digests (written before regsym recorded them, or with
the record removed) is refused: without them no edit of its arrays or its error map could be seen.
"""

from __future__ import annotations

import importlib
import io
import json
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..symbolic.generated import load_generated
from .protocol import ARRAYS, SOLUTION_JSON, Solution, _meta_digest, _sha256, refuse_unfinished, solution_class

# the module that defines each kind regsym ships: loading a folder imports its kind's module only
# (a PINN's does not import torch, the baselines' import CasADi and torch)
KIND_MODULES = {
    "taylor": "baseline.taylor",
    "orbit": "baseline.orbit",
    "disc": "baseline.disc",
    "bounded": "baseline.bounded",
    "torus": "baseline.torus",
    "pinn": "pinn.solution",
}


def kind_class(kind: str) -> type[Solution] | None:
    """The Solution class of ``kind``, its module imported (which registers it); None for a kind
    regsym does not ship."""
    if solution_class(kind) is None and kind in KIND_MODULES:
        importlib.import_module(f"{__package__}.{KIND_MODULES[kind]}")
    return solution_class(kind)


def load_solution(folder: str | Path, *, allow_unfinished: bool = False) -> Solution:
    """The Solution in ``folder`` (any kind), checked whole; InputError naming the file and item
    for anything that does not fit, and for a checkpoint saved while a training ran unless
    ``allow_unfinished`` (the resume's: :func:`regsym.solution.protocol.refuse_unfinished`)."""
    folder = Path(folder)
    meta_path = folder / SOLUTION_JSON
    if not folder.is_dir():
        raise InputError(folder, "folder", "no such Solution folder")
    if not meta_path.is_file():
        raise InputError(folder, SOLUTION_JSON, "missing: not a Solution folder")
    try:
        meta = json.loads(meta_path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise InputError(meta_path, "json", f"truncated or invalid ({exc})") from None
    _check_meta_types(meta_path, meta)
    cls = kind_class(meta["kind"])
    if cls is None:
        raise InputError(meta_path, "kind", f"unknown Solution kind {meta['kind']!r}")
    if not allow_unfinished:
        refuse_unfinished(folder, meta, cls)
    gen = load_generated(meta["model"])
    if gen.code_hash != meta["code_hash"]:
        raise InputError(
            meta_path,
            "code_hash",
            f"the generated code of {meta['model']} changed since this Solution was made; solve again",
        )
    if not (folder / ARRAYS).is_file():
        raise InputError(folder / ARRAYS, "arrays", "missing or truncated (no such file)")
    raw = (folder / ARRAYS).read_bytes()
    _check_integrity(folder, meta_path, meta, raw)
    try:  # allow_pickle=False: an object array is refused, never unpickled
        with np.load(io.BytesIO(raw), allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as exc:  # a damaged zip or .npy header raises any of several types
        raise InputError(folder / ARRAYS, "arrays", f"missing or truncated ({type(exc).__name__}: {exc})") from None
    sol = cls(
        gen=gen,
        formulation=meta["formulation"],
        arrays=arrays,
        config=meta.get("config", {}),
        metrics=meta.get("metrics", {}),
        stats=meta.get("stats", {}),
    )
    sol.check_arrays(meta_path)
    if sol.metrics.get("diverged"):
        raise InputError(
            meta_path,
            "metrics.diverged",
            f"the training that wrote this Solution diverged ({sol.metrics['diverged']}): train again",
        )
    return sol


def _check_integrity(folder: Path, meta_path: Path, meta: dict, arrays_bytes: bytes) -> None:
    """The digests solution.json records; a folder without them is refused."""
    rec = meta.get("integrity")
    if rec is None:
        raise InputError(
            meta_path,
            "integrity",
            "missing: solution.json records no digests of the folder's files (written by a regsym "
            "before 2026-12-14, which did not record them, or edited), so no change to its arrays or "
            "error map could be detected; solve or train again",
        )
    if not (isinstance(rec, dict) and isinstance(rec.get("files"), dict) and isinstance(rec.get("metadata"), str)):
        raise InputError(meta_path, "integrity", "malformed record of the folder's digests: corrupt")
    if _meta_digest(meta) != rec["metadata"]:
        raise InputError(
            meta_path,
            "integrity",
            "solution.json was modified since regsym wrote it (its content "
            "does not match its recorded digest): corrupt or edited; solve again",
        )
    files = rec["files"]
    if files.get(ARRAYS) != _sha256(arrays_bytes):
        raise InputError(
            folder / ARRAYS,
            "arrays",
            "do not match solution.json (sha256 differs): truncated, "
            "modified, or copied from another Solution; solve again",
        )
    for name, digest in files.items():  # the other files regsym wrote (e.g. checkpoint.pt), where present
        p = folder / name
        if name == ARRAYS or not isinstance(name, str) or "/" in name or not p.is_file():
            continue
        if _sha256(p.read_bytes()) != digest:
            raise InputError(
                p,
                "file",
                "modified since regsym wrote it (sha256 differs from solution.json's record): truncated or corrupt",
            )


def _check_meta_types(meta_path: Path, meta) -> None:
    if not isinstance(meta, dict):
        raise InputError(meta_path, "json", f"must be an object, not {type(meta).__name__}: corrupt")
    for key in ("kind", "model", "formulation", "code_hash"):
        if key not in meta:
            raise InputError(meta_path, key, "missing")
        if not isinstance(meta[key], str):
            raise InputError(meta_path, key, f"must be a string, got {meta[key]!r}: corrupt")
    for key in ("config", "metrics", "stats"):
        if not isinstance(meta.get(key, {}), dict):
            raise InputError(meta_path, key, f"must be an object, got {type(meta[key]).__name__}: corrupt")
