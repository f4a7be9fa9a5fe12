"""``poseforge ingest --orient-cmd CMD``: an external orientation proposer.

The proposer (e.g. an Orient-Anything-style network on rendered views) runs in its own
environment as one long-lived process (:class:`pipeline.core.subprocess_jsonl.JsonLinesProcess`,
the plumbing the pose-method command adapter uses too), so it loads its weights once.
For each model poseforge writes one line to its stdin::

    {"type": "model", "id": "duck-3a39d734", "source_path": "...", "category": "duck" | null,
     "model_path": "/tmp/.../model.glb",   # textured GLB in the geometric proposal's frame, metres
     "frame": "+x forward, +y up, origin at the bounding-box centre, metres (glTF axes)",
     "views": [{"name": "front", "path": "/tmp/.../front.png", "K": [[...]], "T_world_cam": [[...]]},
               {"name": "side", ...}, {"name": "top", ...}],
     "proposal": {"up": [0, 1, 0], "forward": [1, 0, 0], "up_confidence": 0.4,
                  "forward_confidence": 0.2, "forward_sign_guess": true}}

``views`` are 256 x 256 PNG renders of that model (:func:`pipeline.geometry.model_views.write_view_pngs`:
ray cast, shaded, the proposal's axes drawn: red +x, green +y, blue +z) from the front (+x),
the side (+z) and the top (+y), with each camera (``K`` px, ``T_world_cam`` in the frame of
``model_path``, metres, OpenCV axes), so a vision model can judge them; the files exist
until the reply is read.

and reads one line back, in the frame of ``model_path``::

    {"up": [ux, uy, uz], "forward": [fx, fy, fz], "confidence": 0.8}
    or {"error": "message"}

``forward`` is made perpendicular to ``up``. A reply replaces the geometric axes
(``up_source: orient-cmd`` in the record, re-centred, symmetry re-detected); an error, a
malformed reply or a reply with zero/parallel vectors keeps the geometric proposal and
becomes a warning on the record. Other stdout lines are logged to stderr. After the last
model poseforge sends ``{"type": "end"}`` and closes stdin (a worker process that ends
closes it as well). Each ingest worker process runs its own proposer.
"""
from __future__ import annotations

import atexit
import tempfile
from pathlib import Path

import numpy as np

from ..core.errors import InputError, PoseforgeError
from ..core.subprocess_jsonl import JsonLinesProcess
from .canonicalize import CanonicalProposal, reframe

#: Pixels (square) of the rendered views sent with every request.
VIEW_SIZE = 256
#: The frame ``model_path`` is written in (sent with every request).
FRAME_TEXT = "+x forward, +y up, origin at the bounding-box centre, metres (glTF axes)"

_PROPOSERS: dict[tuple, JsonLinesProcess] = {}


def proposer(cmd: str, timeout_s: float) -> JsonLinesProcess:
    """This process's proposer for ``cmd`` (started on first use, reused after)."""
    key = (cmd, float(timeout_s))
    proc = _PROPOSERS.get(key)
    if proc is None or proc.proc is None or proc.proc.poll() is not None:
        proc = JsonLinesProcess(cmd, timeout_s=timeout_s, is_reply=lambda o: "up" in o or "error" in o,
                                what="orientation proposer", name="orient-cmd").start()
        _PROPOSERS[key] = proc
    return proc


def close_proposers() -> None:
    """Send the end message to every proposer of this process and wait for them."""
    while _PROPOSERS:
        _, proc = _PROPOSERS.popitem()
        proc.close({"type": "end"})


atexit.register(close_proposers)


def orient_request(record_id: str, source_path: str, category: str | None, model_path: str,
                   prop: CanonicalProposal, views: list[dict] | None = None) -> dict:
    """The request line for one model (see the module docstring); ``views``: the rendered
    views (:func:`pipeline.geometry.model_views.write_view_pngs`)."""
    sc = prop.scores
    return {"type": "model", "id": record_id, "source_path": str(source_path), "category": category,
            "model_path": str(model_path), "frame": FRAME_TEXT, "views": list(views or []),
            "proposal": {"up": [0.0, 1.0, 0.0], "forward": [1.0, 0.0, 0.0],
                         "up_confidence": float(sc.get("up_confidence", 0.0)),
                         "forward_confidence": float(sc.get("forward_confidence", 0.0)),
                         "forward_sign_guess": bool(sc.get("forward_sign_guess", True))}}


def parse_orient_reply(reply: dict) -> tuple[np.ndarray, np.ndarray, float]:
    """``(up (3,), forward (3,), confidence)`` from a reply; :class:`ValueError` says
    what is wrong with a malformed one (``error`` replies included)."""
    if "error" in reply:
        raise ValueError(f"it answered error: {reply['error']}")
    try:
        up = np.asarray(reply["up"], dtype=np.float64).reshape(3)
        forward = np.asarray(reply["forward"], dtype=np.float64).reshape(3)
        conf = float(reply.get("confidence", 0.5))
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"malformed reply ({type(e).__name__}: {e})") from None
    if not (np.isfinite(up).all() and np.isfinite(forward).all() and np.isfinite(conf)):
        raise ValueError("non-finite values in the reply")
    return up, forward, float(np.clip(conf, 0.0, 1.0))


def refine_with_orient_cmd(prop: CanonicalProposal, loaded, options, *, record_id: str, category: str | None,
                           scale_factor: float, colors=None) -> CanonicalProposal:
    """Ask ``options.orient_cmd`` for up and forward of the model in ``prop``'s frame and
    return the re-framed proposal, or ``prop`` with a warning when the proposer fails
    for this model. A proposer that cannot start, exits or times out raises
    :class:`pipeline.core.errors.PoseforgeError` (this model fails, naming the command)."""
    from ..geometry.model_views import write_view_pngs
    from .export import transform_parts, write_glb
    from .loading import join_parts

    T_metric = np.diag([scale_factor] * 3 + [1.0]) @ np.asarray(prop.T, dtype=np.float64)
    with tempfile.TemporaryDirectory(prefix="poseforge-orient-") as tmp:
        glb = Path(tmp) / "model.glb"
        parts = transform_parts(loaded.parts, T_metric)
        write_glb(glb, parts)
        views = write_view_pngs(join_parts(parts), tmp, size=VIEW_SIZE)
        try:
            proc = proposer(options.orient_cmd, options.orient_timeout_s)
            reply = proc.ask(orient_request(record_id, loaded.path, category, str(glb), prop, views))
        except PoseforgeError as e:  # this model fails; the failure line names the command
            raise InputError(f"{e.problem} (--orient-cmd {options.orient_cmd!r})", loaded.path) from None
    try:
        up_c, fwd_c, conf = parse_orient_reply(reply)
        R = np.asarray(prop.T, dtype=np.float64)[:3, :3]
        # the GLB's axes are the proposal's canonical axes (a rotation and a scale of the source)
        return reframe(loaded.mesh, prop, R.T @ up_c, R.T @ fwd_c, colors=colors, tol=options.symmetry_tol,
                       origin="orient-cmd", confidence=conf,
                       reason=f"proposed by --orient-cmd ({proc.command_line}, confidence {conf:.2f})")
    except ValueError as e:
        prop.warnings.append(f"orient-cmd: {e}; kept the geometric proposal")
        return prop
