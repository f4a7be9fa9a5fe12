"""Kill a job in the middle: run a Python snippet in its own process group and SIGKILL
the whole group (the job and its Blender workers) once enough frames are finished."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_and_kill(code: str, root: Path, pattern: str, n_done: int, timeout_s: float = 120.0) -> int:
    """Run ``code`` (with the repo and tests/ importable) until ``root.glob(pattern)``
    finds ``n_done`` files, then kill it; returns how many were found after the kill."""
    prelude = f"import sys\nsys.path[:0] = [{str(REPO)!r}, {str(REPO / 'tests')!r}]\n"
    proc = subprocess.Popen([sys.executable, "-c", prelude + code], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + timeout_s
    try:
        while time.time() < deadline and len(list(root.glob(pattern))) < n_done:
            assert proc.poll() is None, "the job ended before it could be killed"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    return len(list(root.glob(pattern)))
