"""Importing a model file so that regsym notices everything the file does to the process.

A model file is Python, run by import. Exceptions, ``sys.exit()`` and Ctrl-C while it runs are
caught by :func:`import_file` and named. What an exception cannot report -- ``os._exit(0)``, a
signal the file sends itself, ``os.exec*`` -- would end regsym with the file's exit status and no
word (``regsym derive`` exit 0, nothing written). So :func:`run_in_child` runs the import (and
the model's validation) in a forked child process, which sends the finished Model back pickled:
the file runs once, in the child, and a child that ends without sending is a ModelError naming
how it ended. Forking costs a few milliseconds; the parent already holds sympy. Where the result
does not pickle (a class defined in the model file), the parent imports the file itself, now
known to return. Without ``os.fork`` (Windows) or on macOS (where forking a process with system
frameworks loaded is unsafe) the import runs in this process.
"""

from __future__ import annotations

import importlib.util
import os
import pickle
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from ..errors import Interrupted, ModelError

T = TypeVar("T")


def import_file(path: Path):
    """The model file at ``path`` imported as a module (not entered in sys.modules); ModelError
    naming the file for anything it raises, Interrupted for Ctrl-C while it runs."""
    modname = f"regsym_model_{path.stem}"
    spec = importlib.util.spec_from_file_location(modname, path)
    if spec is None or spec.loader is None:
        raise ModelError(path, "file", "cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ModelError:
        raise
    except KeyboardInterrupt:  # Ctrl-C (or the file raising it): an interruption, named
        raise Interrupted(f"while importing the model file {path}") from None
    except SystemExit as exc:  # sys.exit()/exit() in a model file must not end regsym silently
        raise ModelError(
            path, "file", f"called sys.exit({exc.code!r}) while being imported; a model file only defines names"
        ) from None
    except BaseException as exc:  # the user's file failed: say where
        raise ModelError(path, "file", f"raised {type(exc).__name__}: {exc}") from exc
    return module


def can_fork() -> bool:
    """Whether :func:`run_in_child` runs its function in a child process here."""
    return hasattr(os, "fork") and sys.platform != "darwin"


def run_in_child(path: Path, build: Callable[[Path], T]) -> T:
    """``build(path)`` (which imports the model file at ``path``) run in a forked child process,
    its result or its ModelError / Interrupted returned or raised here; ModelError naming the file
    where the child ended without a result (``os._exit``, a signal, ``exec``)."""
    if not can_fork():
        return build(path)
    for stream in (sys.stdout, sys.stderr):  # else the child would write the parent's buffer again
        stream.flush()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: build, send, end without running the parent's exit handlers
        try:
            os.close(r)
            _send(w, build, path)
        finally:
            os._exit(0)
    os.close(w)
    try:
        with os.fdopen(r, "rb") as fh:
            payload = fh.read()
        _, status = os.waitpid(pid, 0)
    except KeyboardInterrupt:  # Ctrl-C reaches both: end the child (ours) and say what was running
        _end(pid)
        raise Interrupted(f"while importing the model file {path}") from None
    if not payload or os.waitstatus_to_exitcode(status) != 0:  # the child ended before sending
        raise ModelError(path, "file", _ended(status))
    try:
        kind, value = pickle.loads(payload)
    except Exception:  # noqa: BLE001 - the result does not unpickle here: build it here
        return build(path)
    if kind == "ok":
        return value
    if kind == "model_error":
        where, item, problem = value
        raise ModelError(where, item, problem)
    if kind == "interrupted":
        raise Interrupted(value)
    if kind == "error":
        raise value
    return build(path)  # "unpicklable": the file returns; its result lives only where it ran


def _send(fd: int, build, path: Path) -> None:
    """In the child: ``build(path)``'s outcome pickled to the pipe ``fd``."""
    try:
        outcome = ("ok", build(path))
    except ModelError as exc:
        outcome = ("model_error", (exc.where, exc.item, exc.problem))
    except Interrupted as exc:
        outcome = ("interrupted", str(exc))
    except BaseException as exc:  # noqa: BLE001 - a fault of regsym's own: raised in the parent
        outcome = ("error", exc)
    try:
        payload = pickle.dumps(outcome)
    except Exception:  # noqa: BLE001 - e.g. a class defined in the model file
        payload = pickle.dumps(("unpicklable", None))
    with os.fdopen(fd, "wb") as fh:
        fh.write(payload)
    for stream in (sys.stdout, sys.stderr):  # what the model file printed
        stream.flush()


def _end(pid: int) -> None:
    """End the child ``pid`` (this module's own) and reap it."""
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass


def _ended(status: int) -> str:
    """How a child that sent no result ended, for the ModelError."""
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = str(sig)
        how = f"was killed by signal {name}"
    else:
        how = f"ended the process (exit status {os.waitstatus_to_exitcode(status)}, e.g. by os._exit())"
    return f"{how} while being imported, without returning; a model file only defines names"
