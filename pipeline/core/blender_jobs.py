"""Blender batch jobs, seen from the pipeline: the one way ``blender_addon/batch.py JOB``
is started.

A job runs under the bpy wheel's Python (``sys.executable batch.py JOB ...``, the
default) or a Blender binary (``BLENDER -b --factory-startup -P batch.py -- JOB ...``),
in the folder holding the ``pipeline`` package, with the environment of
:func:`batch_env`. One-shot jobs (``convert``, ``physics``) run through
:func:`run_batch_job`, whose failures are one :class:`BatchJobError` carrying the job's
own one-line reason; the persistent render worker
(:mod:`pipeline.jobs.worker_process`) builds its command line with
:func:`batch_command` too.

Below :mod:`pipeline.assets`, :mod:`pipeline.planning` and :mod:`pipeline.jobs`, which
all start batch jobs: it imports only :mod:`pipeline.core.errors` and :mod:`pipeline.core.resources`.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

from .errors import PoseforgeError
from .resources import batch_script, import_root

#: The folder holding the pipeline package (site-packages when installed): the batch
#: jobs' import root and working directory.
REPO_ROOT = import_root()
BATCH_SCRIPT = batch_script()
#: What a render needs and lacks when neither the bpy wheel nor a Blender binary is there.
NO_BPY = ("bpy is not importable in this Python ({python}); install poseforge[blender] "
          "(the bpy 5.0.1 wheel, Python 3.11) or pass --blender PATH (Blender >= 4.2)")
#: The line a batch job prints on stderr before it exits with an error (blender_addon/batch.py).
BATCH_ERROR_PREFIX = "poseforge batch: error: "
#: Exit code of ``blender_addon/batch.py`` when Blender is too old for its jobs.
EXIT_UNSUPPORTED_BLENDER = 3


def check_renderer(blender: str | None = None) -> None:
    """Fail at once, before any planning, when no Blender can run the batch jobs: neither
    ``blender`` (a path or a name on ``PATH``) nor, without it, ``bpy`` in this Python.
    The version is checked where Blender runs (``batch.py``: >= 4.2)."""
    if blender:
        if shutil.which(str(blender)) is None:
            raise PoseforgeError("no such Blender executable (--blender)", blender)
        return
    if importlib.util.find_spec("bpy") is None:  # found, not imported: bpy must not load here
        raise PoseforgeError(NO_BPY.format(python=sys.executable))


def batch_error_line(stderr_text: str) -> str | None:
    """The one-line reason a batch job gave (``poseforge batch: error: ...``), if any."""
    lines = [ln for ln in stderr_text.splitlines() if ln.startswith(BATCH_ERROR_PREFIX)]
    return lines[-1][len(BATCH_ERROR_PREFIX):].strip() if lines else None


def batch_command(job: str, args: Sequence[str | os.PathLike] = (), blender: str | None = None) -> list[str]:
    """argv of batch job ``job`` with ``args``: ``sys.executable batch.py JOB ARGS`` (bpy
    wheel) or ``BLENDER -b --factory-startup -P batch.py -- JOB ARGS``."""
    tail = [job, *(os.fspath(a) for a in args)]
    if blender:
        return [str(blender), "-b", "--factory-startup", "-P", str(BATCH_SCRIPT), "--", *tail]
    return [sys.executable, str(BATCH_SCRIPT), *tail]


def batch_env(blender: str | None = None, extra: dict | None = None) -> dict:
    """Environment of a batch job: this one, unbuffered; under a Blender binary the repo
    and this Python's site-packages are appended to Blender's ``sys.path`` (trimesh,
    OpenEXR for ``pipeline``); ``extra`` on top."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    if blender:
        import site

        env["POSEFORGE_EXTRA_SYS_PATH"] = os.pathsep.join([str(REPO_ROOT)] + site.getsitepackages())
    env.update(extra or {})
    return env


#: Why a one-shot job failed: its program could not be started, it ran out of time, or it
#: exited with an error (or without writing what it should have).
BatchFailure = Literal["not-started", "timeout", "failed"]


class BatchJobError(PoseforgeError):
    """A one-shot batch job that failed. ``job``: its name; ``kind``: a
    :data:`BatchFailure`; ``reason``: one line (the job's own ``poseforge batch: error:``
    line, else its last stderr line, else its exit code); ``program``: argv[0]."""

    def __init__(self, job: str, kind: BatchFailure, reason: str, program: str):
        self.job, self.kind, self.reason, self.program = job, kind, reason, program
        super().__init__(f"Blender {job} job {'did not start' if kind == 'not-started' else 'failed'}: {reason}")


def _failure_reason(proc: subprocess.CompletedProcess) -> str:
    """One line saying why a finished batch job failed (see :class:`BatchJobError`)."""
    stderr = proc.stderr or ""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    return batch_error_line(stderr) or (lines[-1].strip() if lines else f"exit code {proc.returncode}")


def run_batch_job(job: str, args: Sequence[str | os.PathLike] = (), blender: str | None = None,
                  timeout_s: float = 1800.0, outputs: Sequence[Path] = (),
                  extra_env: dict | None = None) -> subprocess.CompletedProcess:
    """Run one-shot batch job ``job`` with ``args`` (give paths absolute: it runs in
    :data:`REPO_ROOT`) to the end and return the finished process (``stdout``/``stderr``
    as text). Raises :class:`BatchJobError` when it cannot start, takes longer than
    ``timeout_s`` (it is killed), exits non-zero, or exits 0 without each file of
    ``outputs`` (Blender can exit 0 after a script error)."""
    cmd = batch_command(job, args, blender)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=str(REPO_ROOT),
                              env=batch_env(blender, extra_env))
    except subprocess.TimeoutExpired:
        raise BatchJobError(job, "timeout", f"took longer than {timeout_s:.0f} s", cmd[0]) from None
    except OSError as e:  # no such program, not executable
        raise BatchJobError(job, "not-started", f"cannot run {cmd[0]!r}: {e.strerror or e}", cmd[0]) from None
    if proc.returncode != 0:
        raise BatchJobError(job, "failed", _failure_reason(proc), cmd[0])
    missing = [str(p) for p in outputs if not Path(p).is_file()]
    if missing:
        raise BatchJobError(job, "failed", f"exited 0 without writing {', '.join(missing)}"
                            + (f" ({_failure_reason(proc)})" if (proc.stderr or "").strip() else ""), cmd[0])
    return proc
