"""One writer per output folder: a lock held for the whole run of whatever writes it.

``regsym train``, ``baseline``, ``simulate``, ``grid`` and ``export`` hold the lock of their
``--out`` (regsym.cli.main), a sweep the lock of its folder and each of its jobs the lock of its job
folder (regsym.sweep.run, regsym.sweep.jobs). A second writer of the same folder is refused at once
(InputError, exit 2 on the command line) naming the process that holds it, instead of both
running and one result silently replacing the other.

The lock is ``fcntl.flock`` on a file beside the folder, ``.<name>.lock`` in its parent (beside,
not inside: a folder is replaced whole by renames, regsym.fsutil). The kernel releases a flock
when its process ends, however it ends (SIGKILL included), so a lock whose process died never
blocks: the next writer takes it. The file records its holder (pid, host, command, start) for the
refusal's message, and is removed when the lock is released. A process may take a lock it holds
already (the command line's and a library function's own): the inner one is a no-op.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path

from .errors import InputError

_HELD: dict[str, int] = {}  # the lock files this process holds, and how many times over


def lock_path(target: str | os.PathLike[str]) -> Path:
    """The lock file of folder ``target``: ``.<name>.lock`` beside it."""
    target = Path(os.path.abspath(target))
    return target.parent / f".{target.name}.lock"


@contextlib.contextmanager
def output_lock(target: str | os.PathLike[str], item: str = "output folder", command: str | None = None):
    """Hold the lock of folder ``target`` within this block; InputError (``item`` names the folder
    in it) where another process holds it. ``command``: what this process is, for another's
    refusal (default: its command line). Parent folders it had to create for the lock file are
    removed again where they are left empty."""
    path = lock_path(target)
    key = str(path)
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield path
        finally:
            _HELD[key] -= 1
        return
    created = _make_parents(path.parent, target, item)
    fd = None
    try:
        fd = _acquire(path, target, item, command)
        _HELD[key] = 1
        try:
            yield path
        finally:
            del _HELD[key]
    finally:
        if fd is not None:
            _release(path, fd)
        for d in reversed(created):
            with contextlib.suppress(OSError):
                d.rmdir()  # only where empty


def _make_parents(folder: Path, target, item: str) -> list[Path]:
    """Create ``folder`` and its missing parents; the ones created, outermost first."""
    missing = []
    p = folder
    while not os.path.lexists(p) and p != p.parent:
        missing.append(p)
        p = p.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(target, item, f"cannot be created: {exc.strerror or exc}") from None
    return list(reversed(missing))


def _acquire(path: Path, target, item: str, command: str | None) -> int | None:
    """The open, locked lock file's descriptor; None where the file system has no locks (a note
    says the folder is written unlocked)."""
    for _ in range(50):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except FileNotFoundError:  # its folder was removed by a writer releasing its lock: again
            path.parent.mkdir(parents=True, exist_ok=True)
            continue
        except OSError as exc:
            raise InputError(target, item, f"cannot be locked: {path}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise InputError(
                target,
                item,
                f"is being written by another regsym process ({holder}); wait for it to end, or "
                f"name another folder (its lock is {path}, released when that process ends)",
            ) from None
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                print(f"regsym: note: {target}: written without a lock (the file system has none)", file=sys.stderr)
                return None
            raise InputError(target, item, f"cannot be locked: {path}: {exc.strerror or exc}") from None
        if _same_file(fd, path):
            _record_holder(fd, command)
            return fd
        os.close(fd)  # its holder removed it while releasing: lock the file now there
    raise InputError(target, item, f"cannot be locked: {path} keeps being replaced")


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _record_holder(fd: int, command: str | None) -> None:
    info = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "command": command if command is not None else " ".join(sys.argv),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    data = (json.dumps(info) + "\n").encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, data, 0)


def _read_record(fd: int) -> dict | None:
    try:
        rec = json.loads(os.pread(fd, 65536, 0).decode("utf-8"))
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def _holder(fd: int) -> str:
    """The holder of a lock, in words: 'pid 123, `regsym train ...`, since ...'."""
    rec = _read_record(fd)
    here = rec is not None and rec.get("host") in (None, socket.gethostname())
    if rec is None or (here and not _alive(rec.get("pid"))):  # it has just taken the lock: the
        return "its pid not recorded yet"  # record is still its dead predecessor's, or none
    where = "" if here else f" on {rec['host']}"
    return f"pid {rec.get('pid')}{where}, `{rec.get('command')}`, since {rec.get('started')}"


def _alive(pid) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's: it exists
        return True
    return True


def _release(path: Path, fd: int) -> None:
    """Remove the lock file (while still holding it: a waiting writer then finds it replaced and
    locks the new one), then release and close it."""
    try:
        if _same_file(fd, path):
            with contextlib.suppress(OSError):
                os.unlink(path)
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
