"""One persistent Blender worker process, seen from the pipeline side.

Starts ``blender_addon/batch.py worker`` (under the bpy wheel's Python by default, or a
Blender binary with ``-b --factory-startup -P``), sends one JSON request per frame and
reads the answer: only lines carrying the protocol prefix count; everything Blender
prints goes to the worker's log file. A worker that dies is detected (EOF on its
answers) and reported as a failed request; the caller restarts it.
"""
from __future__ import annotations

import json
import os
import queue
import subprocess
import threading
from pathlib import Path
from typing import Any, TypedDict

from ..core.blender_jobs import BATCH_ERROR_PREFIX as BATCH_ERROR_PREFIX
from ..core.blender_jobs import BATCH_SCRIPT as BATCH_SCRIPT
from ..core.blender_jobs import (
    EXIT_UNSUPPORTED_BLENDER,
    REPO_ROOT,
    batch_command,
    batch_env,
    batch_error_line,
)
from ..core.blender_jobs import NO_BPY as NO_BPY
from ..core.blender_jobs import check_renderer as check_renderer
from ..core.errors import PoseforgeError

#: Must equal ``blender_addon.worker.PREFIX`` (the pipeline never imports blender_addon).
PREFIX = "@@poseforge "


def worker_command(blender: str | None = None, threads: int | None = None) -> list:
    """argv of a worker: ``sys.executable batch.py worker`` (bpy wheel) or
    ``BLENDER -b --factory-startup -P batch.py -- worker`` (:func:`pipeline.core.blender_jobs.batch_command`)."""
    return batch_command("worker", ["--threads", str(int(threads))] if threads else [], blender)


def worker_env(blender: str | None = None, extra: dict | None = None) -> dict:
    """Environment of a worker: :func:`pipeline.core.blender_jobs.batch_env`."""
    return batch_env(blender, extra)


class WorkerAnswer(TypedDict, total=False):
    """One answer line of the worker protocol (``blender_addon/worker.py``; JSON after
    :data:`PREFIX`, a wire format, so a dict). On start ``event`` ``"ready"`` with
    ``pid``, ``blender_version``, ``rss_mb`` and ``device``; ``--list-devices`` answers
    ``event`` ``"devices"`` with ``devices`` (backend → GPU names). Per request: ``id``,
    ``ok``; when ok ``out``, ``meta`` (the frame's meta: timings...), ``seconds``,
    ``rss_mb`` and ``peak_rss_mb`` (MiB); else ``error`` (one line), ``traceback`` and
    ``fatal`` (a protocol error). :func:`pipeline.jobs.runner.render_frame` turns a
    request's answer into a :class:`~pipeline.jobs.records.FrameResult`."""

    event: str
    pid: int
    blender_version: str
    device: dict[str, Any]
    devices: dict[str, list[str]]
    id: int | None
    ok: bool
    out: str
    meta: dict[str, Any]
    seconds: float
    error: str
    traceback: str
    fatal: bool
    rss_mb: float
    peak_rss_mb: float


class WorkerDied(PoseforgeError):
    """The worker process exited (or stopped answering) during a request."""


class WorkerStartError(WorkerDied):
    """The worker process could not be started or never said it was ready."""


class UnusableRenderer(WorkerStartError):
    """The worker's Blender is one the batch jobs do not run on (older than 4.2): every
    start would fail the same way, so the job stops at once."""


class WorkerProcess:
    """A running worker. ``request(spec, out)`` → the worker's answer dict.

    ``log_path``: the worker's stderr (Blender's chatter, tracebacks) is appended there.
    ``timeout_s``: longest wait for one answer before the worker is killed.
    """

    def __init__(self, command: list, log_path: str | Path, env: dict | None = None,
                 timeout_s: float = 1800.0, start_timeout_s: float = 300.0, cpus: set | None = None):
        self.command, self.env = list(command), env
        self.cpus = set(cpus) if cpus else None  # CPU affinity of the process (None: inherit)
        self.log_path = Path(log_path)
        self.timeout_s, self.start_timeout_s = float(timeout_s), float(start_timeout_s)
        self.proc: subprocess.Popen | None = None
        self.info: WorkerAnswer = {}
        self.served = 0
        self._answers: queue.Queue[WorkerAnswer | None] = queue.Queue()
        self._next_id = 0

    # --- life cycle -------------------------------------------------------------------
    def start(self) -> WorkerAnswer:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab")
        log_start = self._log.tell()  # the log is appended to: this start's lines begin here
        self._answers = queue.Queue()
        try:
            cpus = self.cpus
            pin = (lambda: os.sched_setaffinity(0, cpus)) if cpus else None
            self.proc = subprocess.Popen(
                self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
                env=self.env, cwd=str(REPO_ROOT), text=True, encoding="utf-8", bufsize=1, preexec_fn=pin,
            )
        except OSError as e:
            raise WorkerStartError(f"cannot start a Blender worker ({self.command[0]}): {e.strerror or e}") from None
        threading.Thread(target=self._read_answers, args=(self.proc, self._answers), daemon=True).start()
        try:
            self.info = self._wait_answer(self.start_timeout_s)
        except WorkerDied as e:
            reason = self._batch_error_since(log_start)
            detail = f"{reason} (log: {self.log_path})" if reason else e.problem
            unusable = self.proc.poll() == EXIT_UNSUPPORTED_BLENDER
            raise (UnusableRenderer if unusable else WorkerStartError)(f"Blender worker did not start: {detail}") from None
        if self.info.get("event") != "ready":
            raise WorkerStartError(f"Blender worker did not start: {self.info.get('error', self.info)} (log: {self.log_path})")
        self.served = 0
        return self.info

    def _batch_error_since(self, offset: int) -> str | None:
        """The batch job's one-line error in the log after byte ``offset``, if it wrote one."""
        self._log.flush()
        try:
            with open(self.log_path, "rb") as f:
                f.seek(offset)
                return batch_error_line(f.read().decode("utf-8", "replace"))
        except OSError:
            return None

    @staticmethod
    def _read_answers(proc: subprocess.Popen, answers: queue.Queue[WorkerAnswer | None]) -> None:
        assert proc.stdout is not None  # started with stdout=PIPE
        for line in proc.stdout:
            if line.startswith(PREFIX):
                try:
                    answers.put(json.loads(line[len(PREFIX):]))
                except ValueError:
                    continue
        answers.put(None)  # EOF: the worker is gone

    def _wait_answer(self, timeout_s: float) -> WorkerAnswer:
        try:
            answer = self._answers.get(timeout=timeout_s)
        except queue.Empty:
            self.kill()
            raise WorkerDied(f"worker gave no answer in {timeout_s:.0f} s and was killed (log: {self.log_path})") from None
        if answer is None:
            code = self.proc.wait() if self.proc else None
            raise WorkerDied(f"worker exited with code {code} (log: {self.log_path})")
        return answer

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def request(self, spec: dict, out: str | Path) -> WorkerAnswer:
        """Render ``spec`` into ``out``; the answer (``ok``, ``meta``, ``error``, ``rss_mb``).

        Raises :class:`WorkerDied` when the process dies or times out."""
        if not self.alive:
            self.start()
        self._next_id += 1
        # started above, with stdin=PIPE
        assert self.proc is not None and self.proc.stdin is not None
        try:
            self.proc.stdin.write(json.dumps({"id": self._next_id, "spec": spec, "out": str(out)}) + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            self.kill()
            raise WorkerDied(f"worker pipe closed (log: {self.log_path})") from None
        answer = self._wait_answer(self.timeout_s)
        self.served += 1
        return answer

    def close(self, timeout_s: float = 10.0) -> int | None:
        """Ask the worker to quit; kill it if it does not. Returns its exit code."""
        if self.proc is None:
            return None
        if self.alive:
            assert self.proc.stdin is not None  # started with stdin=PIPE
            try:
                self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.proc.stdin.close()
            except (BrokenPipeError, OSError):
                pass
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.kill()
        code = self.proc.wait()
        self._log.close()
        return code

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.close()
