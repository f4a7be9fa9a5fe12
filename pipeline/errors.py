"""Errors that reach the user as one line naming the file and the problem."""
from __future__ import annotations

import os


class PoseforgeError(Exception):
    """A user-facing failure: ``str(err)`` is ``"<path>: <problem>"`` when a path is known."""

    def __init__(self, problem: str, path: str | os.PathLike | None = None):
        self.problem = problem
        self.path = None if path is None else os.fspath(path)
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


class InputError(PoseforgeError):
    """Bad input data (a mesh, a JSON file, a results CSV ...)."""
