"""Atomic writes: a file or a whole folder appears complete or not at all.

Every folder regsym writes carries a marker file, ``.regsym-output`` (JSON: the
kind of output and the files regsym wrote there). An existing folder is
replaced only when it is regsym's own output of the same kind and holds nothing
but the files regsym wrote (or is empty); anything else -- a folder of the
user's files, another kind of output (a Solution named as a simulation's
``--out``), a regsym folder the user added files to, a regular file -- is
refused with :class:`InputError`. With ``force`` (the CLI's ``--force``) such a
folder is *moved aside* to ``<name>.old-<n>`` beside it, never deleted.

A folder written before the marker existed is recognised as regsym's when every
file in it is one that the new write also writes (the same kind of output); for a
grid, its report/ of report.md and PNGs counts as regsym's too.
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from .errors import InputError

MARKER = ".regsym-output"

# the file that identifies each kind of output (and the kind inferred from the files written)
SIGNATURES = {
    "solution": "solution.json",
    "generated": "manifest.json",
    "export": "export.json",
    "grid": "cells.json",
    "simulate": "trace.csv",
    "report": "report.md",
}

_FORCE = contextvars.ContextVar("regsym_force", default=False)


@contextlib.contextmanager
def forcing(flag: bool = True):
    """Within this block, folders that may not be replaced are moved aside (the CLI's --force)."""
    token = _FORCE.set(bool(flag))
    try:
        yield
    finally:
        _FORCE.reset(token)


def write_bytes_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file beside it and a rename: the file is
    the old one or the new one, never a part."""
    path = Path(path)
    _make_parent(path, "file")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def infer_kind(names) -> str:
    """The kind of output a folder of files ``names`` is, by its signature file (SIGNATURES);
    "output" if none."""
    names = set(names)
    for kind, sig in SIGNATURES.items():
        if sig in names:
            return kind
    return "output"


def read_marker(folder: Path) -> dict | None:
    """The marker of a folder regsym wrote ({'kind', 'files', ...}), or None."""
    p = Path(folder) / MARKER
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("kind"), str) or not isinstance(data.get("files"), list):
        return None
    return data


def _files_in(folder: Path) -> set[str]:
    out = set()
    for dirpath, dirnames, filenames in os.walk(folder):
        for n in filenames + [d for d in dirnames if os.path.islink(os.path.join(dirpath, d))]:
            out.add(Path(os.path.relpath(os.path.join(dirpath, n), folder)).as_posix())
    return out


def _nested_outputs(target: Path, existing: set[str]) -> set[str]:
    """Files of regsym outputs inside ``target`` (a grid's report/): subfolders with a marker
    that lists them. They are regsym's, so replacing a regsym folder ``target`` may remove them
    (only then: a folder of the user's runs is not regsym's even if every run is)."""
    owned = set()
    for rel in existing:
        parts = rel.split("/")
        if len(parts) > 1 and parts[-1] == MARKER:
            sub = "/".join(parts[:-1])
            m = read_marker(target / sub)
            if m is not None:
                owned |= {f"{sub}/{f}" for f in map(str, m["files"])} | {rel}
    return owned & existing


def _listing(names, k: int = 3) -> str:
    names = sorted(names)
    return ", ".join(names[:k]) + (f" and {len(names) - k} more" if len(names) > k else "")


def why_not_replaceable(target: Path, kind: str, new_names=None) -> str | None:
    """None if ``target`` may be replaced by a ``kind`` output (files ``new_names``), else why not.

    With ``new_names`` None (a check before the output is computed), a folder
    without a marker passes when it holds the kind's signature file; the write
    itself then applies the exact rule.
    """
    target = Path(target)
    if target.is_symlink():
        return "is a symbolic link, not a folder regsym wrote"
    if not target.exists():
        return None
    if not target.is_dir():
        return "is a file, not a folder"
    existing = _files_in(target)
    if not existing:
        return None
    marker = read_marker(target) if MARKER in existing else None
    if marker is not None:
        if marker["kind"] != kind:
            return f"holds regsym {marker['kind']} output, not {kind} output"
        foreign = existing - set(map(str, marker["files"])) - {MARKER} - _nested_outputs(target, existing)
        if foreign:
            return f"holds files regsym did not write ({_listing(foreign)})"
        return None
    if new_names is None:
        ok = SIGNATURES.get(kind) in existing
    else:
        ok = existing - (_legacy_report(existing) if kind == "grid" else set()) <= set(new_names)
    return None if ok else "is not empty and not a regsym output"


def _legacy_report(existing: set[str]) -> set[str]:
    """A grid's report/ written before the marker existed (report.md and PNGs only, complete or not)."""
    files = {f for f in existing if f.startswith("report/")}
    ok = all(f.count("/") == 1 and (f == "report/report.md" or f.endswith(".png")) for f in files)
    return files if ok else set()


def check_output_folder(target: Path, kind: str, *, force: bool | None = None, item: str = "output folder") -> None:
    """Refuse early (before a long computation) an output folder that cannot be written or replaced.
    ``item`` names it in the message (e.g. 'report folder'; the CLI gives its flag)."""
    target = Path(os.path.abspath(target))
    _check_parent_writable(target, item)
    _check_not_cwd(target, item)
    force = _FORCE.get() if force is None else force
    problem = why_not_replaceable(target, kind)
    if problem and not force:
        raise _refusal(target, item, problem)


def _refusal(target: Path, item: str, problem: str) -> InputError:
    return InputError(
        target,
        item,
        f"{problem}; regsym does not replace it (name another folder, or force it "
        "to move it aside to <name>.old-<n>; nothing is deleted)",
        remedy={"force": True},
    )


def _check_not_cwd(target: Path, item: str) -> None:
    cwd = Path.cwd()
    if cwd == target or target in cwd.parents:
        raise InputError(target, item, "is the current folder or contains it; name a folder inside it")


def _first_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _check_parent_writable(target: Path, item: str) -> None:
    anc = _first_existing(target.parent)
    if not anc.is_dir():
        raise InputError(target, item, f"cannot be created: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise InputError(target, item, f"cannot be created: no permission to write in {anc}")


def _make_parent(path: Path, item: str) -> None:
    _check_parent_writable(Path(os.path.abspath(path)), item)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(path, item, f"cannot be created: {exc.strerror or exc}") from None


def _aside_name(target: Path) -> Path:
    n = 1
    while os.path.lexists(target.parent / f"{target.name}.old-{n}"):
        n += 1
    return target.parent / f"{target.name}.old-{n}"


def write_tree_atomically(
    target: Path,
    files: dict[str, bytes],
    *,
    kind: str | None = None,
    marker: dict | None = None,
    force: bool | None = None,
    item: str = "output folder",
) -> Path | None:
    """Replace folder ``target`` by one holding exactly ``files`` ({relative path: bytes}) and the marker.

    The new tree is written beside the target and swapped in by renames, so an
    error (or Ctrl-C) while writing leaves the old folder as it was. ``kind``
    (default: inferred from the file names) is recorded in the marker with the
    file list and ``marker``'s extra entries. A target that is not replaceable
    (see the module docstring) raises InputError, or with ``force`` (default:
    the CLI's --force) is moved aside; returns where it was moved, else None. ``item``
    names the folder in messages (e.g. 'report folder'; the CLI gives its flag).
    """
    target = Path(os.path.abspath(target))
    if MARKER in files:
        raise ValueError(f"{MARKER} is written by write_tree_atomically itself")
    kind = kind or infer_kind(files)
    force = _FORCE.get() if force is None else force
    _check_not_cwd(target, item)
    problem = why_not_replaceable(target, kind, set(files))
    if problem and not force:
        raise _refusal(target, item, problem)
    _make_parent(target, item)
    try:
        staging = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.new."))
    except OSError as exc:
        raise InputError(target, item, f"cannot be written in {target.parent}: {exc.strerror or exc}") from None
    old = aside = None
    try:
        for rel, data in files.items():
            p = staging / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        info = {"kind": kind, "files": sorted(files), **(marker or {})}
        (staging / MARKER).write_text(json.dumps(info, indent=1, sort_keys=True) + "\n")
        if os.path.lexists(target):
            if problem:
                aside = _aside_name(target)
                os.replace(target, aside)
            else:
                old = target.parent / f".{target.name}.old.{os.getpid()}"
                if os.path.lexists(old):
                    shutil.rmtree(old, ignore_errors=True)
                os.replace(target, old)
        os.replace(staging, target)
    except BaseException as exc:
        shutil.rmtree(staging, ignore_errors=True)
        moved = old or aside
        if moved is not None and not os.path.lexists(target):
            os.replace(moved, target)  # interrupted between the two renames: put the old one back
        if isinstance(exc, OSError):  # disk full, permissions, a name the file system refuses
            raise InputError(
                target, item, f"cannot be written: {exc.strerror or exc}; the previous contents (if any) are unchanged"
            ) from None
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    if aside is not None:
        print(f"regsym: note: {target} {problem}: moved it to {aside} (forced)", file=sys.stderr)
    return aside
