"""Run an external pose method over a JSON-lines protocol (version 2).

The method is one long-lived process (``--cmd "python run_foundationpose.py"``), so it
loads its weights once. ``poseforge predict --mode`` says which setting it runs in, and
every request names it in ``"mode"`` (a method answers ``{"error": ...}`` to a mode it
does not support). For each image, one line on its stdin (units: ``K`` px, depth PNG ×
``depth_scale`` = mm, ``R`` object → camera, ``t`` metres, OpenCV camera)::

    {"type": "image", "mode": "model-based", "scene_id": 1, "im_id": 0,
     "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "width": 640, "height": 480,
     "rgb_path": "...", "depth_path": "...", "depth_scale": 0.1,
     "instances": [{"obj_id": 3, "inst": 0, "mask_visib_path": "...", "bbox_visib": [x, y, w, h],
                    ...what the mode gives, nothing more:
                    model-based:      "model_path": "models/obj_000003.ply" (mm), "model_glb_path" (if any)
                    category-level:   "category": "mug"
                    reference-based:  "anchor": {"scene_id", "im_id", "inst", "obj_id", "K", "width", "height",
                                                 "rgb_path", "depth_path", "depth_scale", "mask_visib_path",
                                                 "bbox_visib", "R": 3x3, "t": [3] m}
                    generated-model:  "anchor" as above, "generated_model_path": unit-sphere mesh (no units)
                   }]}

and reads one line back::

    {"predictions": [{"obj_id": 3, "inst": 0, "R": [[...]], "t": [x, y, z],   # metres, OpenCV camera
                      "size": [sx, sy, sz], "score": 0.9, "time": 0.05, "shape_points": [[...]]}]}
    or {"error": "message"}

``size`` (m, full extents of the canonical box) is optional; a prediction without one
fails every IoU threshold unless ``poseforge eval --oracle-size``. In the
``relative-rotation`` mode each request is a pair of views of one object (no poses)::

    {"type": "pair", "mode": "relative-rotation", "scene_id": 1, "obj_id": 3,
     "ref": {view as "anchor" above, without R, t}, "query": {view}}

answered by ``{"R": [[...]]}`` (``R_query ≈ R R_ref``) or ``{"error": "message"}``.

Other stdout lines (a method's own logging) are passed to stderr, not parsed. After the
last request poseforge sends ``{"type": "end"}`` and closes stdin. An ``error`` reply
costs that request only; a prediction that is malformed, non-finite or not a rotation
(‖RᵀR − I‖ > 1e-3, det ≤ 0) is dropped and recorded in ``failures``; a method that
exits or stops answering within ``timeout_s`` fails the run with a message naming the
command.
"""
from __future__ import annotations

import shlex

import numpy as np

from ..core.errors import InputError, PoseforgeError
from ..core.frames import snap_rotation
from ..core.subprocess_jsonl import JsonLinesProcess
from ..evaluation.predictions import Prediction, check_size


class CommandMethod:
    """A pose method run as a child process speaking the JSON-lines protocol of this
    module's docstring: ``cmd`` (a shell-split string or an argv list) is started once,
    gets one request per query (poses answered in metres, OpenCV camera frame) and is
    ended when the ``with`` block exits; ``timeout_s`` bounds each answer."""

    name = "command"

    def __init__(self, cmd: str | list[str], timeout_s: float = 600.0, cwd: str | None = None, name: str | None = None,
                 query_mode: str = "category-level"):
        self.argv = shlex.split(cmd) if isinstance(cmd, str) else list(cmd)
        if not self.argv:
            raise PoseforgeError("empty --cmd for the command adapter")
        self.timeout_s = float(timeout_s)
        self.cwd = cwd
        self.name = name or self.argv[-1]
        self.query_mode = query_mode
        self.failures: list[dict] = []
        # process plumbing shared with the other JSON-lines commands (ingest --orient-cmd)
        self._io = JsonLinesProcess(self.argv, timeout_s=self.timeout_s, cwd=cwd, name=self.name, what="method")

    def __enter__(self):
        self._io.start()
        return self

    def __exit__(self, *exc):
        self._io.close({"type": "end"})
        return False

    def _reply(self, keys=("predictions", "error")) -> dict:
        return self._io.reply(keys)

    def _send(self, message: dict) -> None:
        self._io.send(message)

    def predict_pair(self, query) -> np.ndarray | None:
        """``R_rel (3, 3)`` of a :class:`~pipeline.adapters.queries.PairQuery`, or ``None``."""
        self._send({"type": "pair", **query.to_request()})
        reply = self._reply(keys=("R", "error"))
        where = {"scene_id": query.scene_id, "im_id": query.query.im_id}
        if "error" in reply:
            self.failures.append({**where, "reason": f"pair with image {query.ref.im_id}: {reply['error']}"})
            return None
        try:
            R = np.asarray(reply["R"], dtype=np.float64).reshape(3, 3)
            return snap_rotation(R, f"pair with image {query.ref.im_id}", " ".join(self.argv))
        except (TypeError, ValueError, InputError) as e:
            self.failures.append({**where, "reason": f"pair with image {query.ref.im_id} malformed: {e}"})
            return None

    def predict(self, query) -> list:
        self._send({"type": "image", **query.to_request()})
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
                R = snap_rotation(R, "R", None)
                if size is not None:
                    check_size(size, "size", None)
                out.append(Prediction(query.scene_id, query.im_id, int(p["obj_id"]), R, t, size=size,
                                      score=float(p.get("score", 1.0)), time=float(p.get("time", -1.0)),
                                      inst=int(p["inst"]) if p.get("inst") is not None else None, shape_points=pts))
            except (KeyError, TypeError, ValueError, InputError) as e:
                self.failures.append({"scene_id": query.scene_id, "im_id": query.im_id,
                                      "reason": f"prediction {i} malformed: {e}"})
        return out
