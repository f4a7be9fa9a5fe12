"""The check every API call makes first.

Worker processes started with ``spawn`` (the scene writers beside the renderers) import
the calling script again before they run. A script whose poseforge calls are not under
``if __name__ == "__main__":`` would then run them a second time in each worker (planning
and ingesting beside the real run) before Python stops it; poseforge refuses at the first
call instead, with one line saying what to do.
"""
from __future__ import annotations

import multiprocessing
import sys

from ..core.errors import PoseforgeError

NO_MAIN_GUARD = ("a poseforge worker process is importing your script again (Python's spawn start method): "
                 "put the script's poseforge calls under `if __name__ == \"__main__\":`")


def refuse_reimported_script() -> None:
    """Raise :class:`PoseforgeError` when running inside a ``spawn`` worker that is
    importing the main script and has not started its own work yet: the script runs as
    ``__mp_main__`` then, beside the worker's own ``__main__`` (everywhere else
    :mod:`multiprocessing` makes them one module), before the worker knows its parent."""
    rerun = sys.modules.get("__mp_main__") is not sys.modules.get("__main__")
    if rerun and multiprocessing.parent_process() is None:
        raise PoseforgeError(NO_MAIN_GUARD)
