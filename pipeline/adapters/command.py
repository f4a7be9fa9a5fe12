"""Run an external pose method over a JSON-lines protocol.

The method is one long-lived process (``--cmd "python run_foundationpose.py"``), so it
loads its weights once. For each image poseforge writes one line to its stdin::

    {"type": "image", "scene_id": 1, "im_id": 0, "K": [[...]], "width": 640, "height": 480,
     "rgb_path": "...", "depth_path": "...", "depth_scale": 0.1,
     "instances": [{"obj_id": 3, "inst": 0, "mask_visib_path": "...", "bbox_visib": [x, y, w, h],
                    "category": "mug"}]}

and reads one line back::

    {"predictions": [{"obj_id": 3, "inst": 0, "R": [[...]], "t": [x, y, z],   # metres, OpenCV camera
                      "size": [sx, sy, sz], "score": 0.9, "shape_points": [[...]]}]}
    or {"error": "message"}

Other stdout lines (a method's own logging) are passed to stderr, not parsed. After the
last image poseforge sends ``{"type": "end"}`` and closes stdin. An ``error`` reply
costs that image's predictions only; a method that exits or stops answering within
``timeout_s`` fails the run with a message naming the command.
"""
from __future__ import annotations

import json
import queue
import shlex
import subprocess
import sys
import threading

import numpy as np

from ..errors import PoseforgeError
from ..evaluation.predictions import Prediction


class CommandMethod:
    name = "command"

    def __init__(self, cmd: str | list[str], timeout_s: float = 600.0, cwd: str | None = None, name: str | None = None):
        self.argv = shlex.split(cmd) if isinstance(cmd, str) else list(cmd)
        if not self.argv:
            raise PoseforgeError("empty --cmd for the command adapter")
        self.timeout_s = float(timeout_s)
        self.cwd = cwd
        self.name = name or self.argv[-1]
        self.failures: list[dict] = []
        self._proc = None
        self._lines: queue.Queue[str | None] = queue.Queue()

    def _read_stdout(self):
        for line in self._proc.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def __enter__(self):
        try:
            self._proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                          cwd=self.cwd, bufsize=1)
        except OSError as e:
            raise PoseforgeError(f"cannot start method command: {e}", self.argv[0]) from None
        threading.Thread(target=self._read_stdout, daemon=True).start()
        return self

    def __exit__(self, *exc):
        if self._proc is None:
            return False
        try:
            self._proc.stdin.write(json.dumps({"type": "end"}) + "\n")
            self._proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        try:
            self._proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._proc.kill()
        return False

    def _reply(self) -> dict:
        while True:
            try:
                line = self._lines.get(timeout=self.timeout_s)
            except queue.Empty:
                raise PoseforgeError(f"method gave no answer within {self.timeout_s:.0f} s", " ".join(self.argv)) from None
            if line is None:
                code = self._proc.wait()
                raise PoseforgeError(f"method exited (code {code}) before answering", " ".join(self.argv))
            text = line.strip()
            if text.startswith("{"):
                try:
                    reply = json.loads(text)
                except json.JSONDecodeError:
                    reply = None
                if isinstance(reply, dict) and ("predictions" in reply or "error" in reply):
                    return reply
            print(f"[{self.name}] {line.rstrip()}", file=sys.stderr)

    def predict(self, query) -> list:
        try:
            self._proc.stdin.write(json.dumps({"type": "image", **query.to_request()}) + "\n")
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise PoseforgeError("method closed its input", " ".join(self.argv)) from None
        reply = self._reply()
        if "error" in reply:
            self.failures.append({"scene_id": query.scene_id, "im_id": query.im_id, "reason": str(reply["error"])})
            return []
        out = []
        for i, p in enumerate(reply.get("predictions") or []):
            try:
                R = np.asarray(p["R"], dtype=np.float64).reshape(3, 3)
                t = np.asarray(p["t"], dtype=np.float64).reshape(3)
                size = np.asarray(p["size"], dtype=np.float64).reshape(3) if p.get("size") is not None else None
                pts = np.asarray(p["shape_points"], dtype=np.float64).reshape(-1, 3) if p.get("shape_points") is not None else None
                if not all(np.all(np.isfinite(a)) for a in (R, t, size, pts) if a is not None):
                    raise ValueError("non-finite values")
                out.append(Prediction(query.scene_id, query.im_id, int(p["obj_id"]), R, t, size=size,
                                      score=float(p.get("score", 1.0)), time=float(p.get("time", -1.0)),
                                      inst=int(p["inst"]) if p.get("inst") is not None else None, shape_points=pts))
            except (KeyError, TypeError, ValueError) as e:
                self.failures.append({"scene_id": query.scene_id, "im_id": query.im_id,
                                      "reason": f"prediction {i} malformed: {e}"})
        return out
