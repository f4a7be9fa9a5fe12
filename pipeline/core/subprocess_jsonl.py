"""A long-lived external process spoken to in JSON lines (one request line on its
stdin, one reply line on its stdout).

The plumbing of every external-command protocol of poseforge (the pose-method command
adapter, ``ingest --orient-cmd``): the process runs in its own environment and loads its
weights once; lines on its stdout that are not a reply (its own logging) go to stderr
prefixed with its name; a process that exits or stays silent for ``timeout_s`` raises
:class:`pipeline.core.errors.PoseforgeError` naming the command. ``close`` sends the end
message, closes stdin and waits (killing it after ``wait_s``).
"""
from __future__ import annotations

import json
import queue
import shlex
import subprocess
import sys
import threading
from collections.abc import Callable
from typing import Literal

from .errors import PoseforgeError


class JsonLinesProcess:
    """One external process. ``cmd``: a shell-style string or an argv list;
    ``is_reply(obj) -> bool``: which JSON objects on stdout are replies (others are
    logged); ``name``: prefix of its logged lines (default the last argv word); ``what``:
    what it is in error messages (``"method"`` → "cannot start method command: ...",
    "method exited (code 1) before answering")."""

    def __init__(self, cmd: str | list[str], timeout_s: float = 600.0, cwd: str | None = None,
                 name: str | None = None, is_reply: Callable[[dict], bool] = lambda obj: True,
                 what: str = "external"):
        self.argv = shlex.split(cmd) if isinstance(cmd, str) else list(cmd)
        if not self.argv:
            raise PoseforgeError(f"empty {what} command")
        self.timeout_s = float(timeout_s)
        self.cwd = cwd
        self.name = name or self.argv[-1]
        self.is_reply = is_reply
        self.what = what
        self.proc: subprocess.Popen | None = None
        self._lines: queue.Queue[str | None] = queue.Queue()

    @property
    def command_line(self) -> str:
        return " ".join(self.argv)

    def start(self) -> JsonLinesProcess:
        try:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                         cwd=self.cwd, bufsize=1)
        except OSError as e:
            raise PoseforgeError(f"cannot start {self.what} command: {e}", self.argv[0]) from None
        threading.Thread(target=self._read_stdout, daemon=True).start()
        return self

    def _read_stdout(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None  # started with stdout=PIPE
        for line in self.proc.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def send(self, obj: dict) -> None:
        """Write one request line; a process that closed its input raises."""
        assert self.proc is not None and self.proc.stdin is not None, "send() before start()"
        try:
            self.proc.stdin.write(json.dumps(obj) + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            raise PoseforgeError(f"{self.what} closed its input", self.command_line) from None

    def reply(self, keys: tuple[str, ...] | None = None) -> dict:
        """The next reply object (non-reply stdout lines are logged to stderr); ``keys``:
        a reply is an object holding any of these (default: ``is_reply``)."""
        is_reply = self.is_reply if keys is None else (lambda obj: any(k in obj for k in keys))
        while True:
            try:
                line = self._lines.get(timeout=self.timeout_s)
            except queue.Empty:
                raise PoseforgeError(f"{self.what} gave no answer within {self.timeout_s:.0f} s", self.command_line) from None
            if line is None:  # the reader thread saw EOF: the process was started
                assert self.proc is not None
                code = self.proc.wait()
                raise PoseforgeError(f"{self.what} exited (code {code}) before answering", self.command_line)
            text = line.strip()
            if text.startswith("{"):
                try:
                    obj = json.loads(text)
                except json.JSONDecodeError:
                    obj = None
                if isinstance(obj, dict) and is_reply(obj):
                    return obj
            print(f"[{self.name}] {line.rstrip()}", file=sys.stderr)

    def ask(self, obj: dict) -> dict:
        """:meth:`send` then :meth:`reply`."""
        self.send(obj)
        return self.reply()

    def close(self, end_message: dict | None = None, wait_s: float = 30.0) -> None:
        if self.proc is None:
            return
        assert self.proc.stdin is not None  # started with stdin=PIPE
        try:
            if end_message is not None:
                self.proc.stdin.write(json.dumps(end_message) + "\n")
            self.proc.stdin.close()
        except (BrokenPipeError, OSError, ValueError):
            pass
        try:
            self.proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self) -> JsonLinesProcess:
        return self.start()

    def __exit__(self, *exc) -> Literal[False]:
        self.close({"type": "end"})
        return False
