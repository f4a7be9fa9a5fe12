"""Errors that reach the user as one line naming the file and the problem."""
from __future__ import annotations

import errno
import os


class PoseforgeError(Exception):
    """A user-facing failure: ``str(err)`` is ``"<path>: <problem>"`` when a path is known."""

    def __init__(self, problem: str, path: str | os.PathLike | None = None):
        self.problem = problem
        self.path = None if path is None else os.fspath(path)
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


class InputError(PoseforgeError):
    """Bad input data (a mesh, a JSON file, a results CSV ...)."""


class OutputError(PoseforgeError):
    """An output file could not be written (a full disk, a read-only folder ...)."""


#: ``errno`` values that mean the output disk (or the user's quota on it) is full.
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


def is_disk_full(err: BaseException) -> bool:
    """Whether ``err`` is an ``OSError`` saying the disk or the quota is full."""
    return isinstance(err, OSError) and err.errno in DISK_FULL_ERRNOS


def disk_full_error(path: str | os.PathLike | None) -> OutputError:
    """The one line for a write that found the disk full: which file, what, and that a
    re-run resumes (every writer is atomic and resumable, so nothing finished is lost)."""
    return OutputError("cannot write: the disk is full (no space left on device); free space and "
                       "re-run the same command: finished work is kept and the run resumes", path)
