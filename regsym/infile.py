"""An input file that must be a regular file: what else the path names, in words.

Every file regsym reads as input (a model file, a points CSV, a training or grid config, a sweep
file) is checked by :func:`regular_file` first: a path that names a folder, a FIFO, a device or
a socket is an InputError that says which (reading a FIFO would wait for a writer, a device
would read without end), a missing path "no such ... file". Nothing here reads the file.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from .errors import InputError

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, in words ("a folder", "a FIFO (named pipe)", ...)."""
    for test, words in _KINDS:
        if test(mode):
            return words
    return "a regular file" if stat.S_ISREG(mode) else "a special file"


def regular_file(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a Path where it names a regular file (symbolic links followed); InputError
    naming the path otherwise: "no such <what> file", a dangling symbolic link, or what the path
    is instead ("is a folder, not a <what> file")."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        if p.is_symlink():
            raise InputError(p, "file", f"is a symbolic link to {os.readlink(p)}, which does not exist") from None
        raise InputError(p, "file", f"no such {what} file") from None
    except OSError as exc:  # e.g. a folder on the way that may not be searched
        raise InputError(p, "file", f"cannot be looked up ({exc.strerror or exc})") from None
    if not stat.S_ISREG(mode):
        raise InputError(p, "file", f"is {file_kind(mode)}, not a {what} file")
    return p
