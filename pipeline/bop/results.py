"""BOP results CSV: ``scene_id,im_id,obj_id,score,R,t,time``.

``R``: 9 floats row-major, space-separated; ``t``: 3 floats, mm; ``time``: seconds per
image (``-1`` when unknown). The header line is optional on reading and always
written. A malformed line raises :class:`~pipeline.core.errors.InputError` naming the file
and the line number; nothing is skipped silently. ``R`` is read through
:func:`pipeline.core.frames.snap_rotation`: a rotation (within its tolerance) is snapped to
the nearest one, so float32 estimates score exactly; anything else is an error.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.frames import snap_rotation
from ..core.io_utils import atomic_path

HEADER = "scene_id,im_id,obj_id,score,R,t,time"


@dataclass
class BopEstimate:
    """One pose estimate: ``R (3, 3)``, ``t (3,)`` mm, model → camera."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    time: float = -1.0


def _floats(text: str, n: int, what: str, path: Path, lineno: int) -> np.ndarray:
    parts = text.split()
    if len(parts) != n:
        raise InputError(f"line {lineno}: {what} needs {n} numbers, found {len(parts)}", path)
    try:
        vals = np.array([float(p) for p in parts])
    except ValueError:
        raise InputError(f"line {lineno}: {what} is not numeric", path) from None
    if not np.all(np.isfinite(vals)):
        raise InputError(f"line {lineno}: {what} has non-finite values", path)
    return vals


def read_results_csv(path: str | Path, rotation_problems: list[str] | None = None) -> list[BopEstimate]:
    """All estimates of a BOP results file, in file order, ``R`` snapped to the nearest
    rotation.

    A line whose ``R`` is not a rotation is an :class:`InputError`, or, when a
    ``rotation_problems`` list is given (importers that keep the valid rest), its one-line
    message is appended there and the line left out.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a BOM, as spreadsheet programs write, is not data
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read: {e}", path) from None
    out = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        if lineno == 1 and line.replace(" ", "").startswith("scene_id,"):
            continue
        cols = line.split(",")
        if len(cols) not in (6, 7):
            raise InputError(f"line {lineno}: expected 7 comma-separated fields ({HEADER}), found {len(cols)}", path)
        try:
            scene_id, im_id, obj_id = (int(c) for c in cols[:3])
            score = float(cols[3])
            time = float(cols[6]) if len(cols) == 7 and cols[6].strip() else -1.0
        except ValueError:
            raise InputError(f"line {lineno}: scene_id, im_id, obj_id must be integers and score, time numbers", path) from None
        R = _floats(cols[4], 9, "R", path, lineno).reshape(3, 3)
        t = _floats(cols[5], 3, "t", path, lineno)
        try:
            R = snap_rotation(R, f"line {lineno} (scene {scene_id} image {im_id} obj_id {obj_id})", path)
        except InputError as e:
            if rotation_problems is None:
                raise
            rotation_problems.append(str(e))
            continue
        out.append(BopEstimate(scene_id, im_id, obj_id, score, R, t, time))
    return out


def write_results_csv(path: str | Path, estimates: Iterable[BopEstimate]) -> None:
    """Write estimates atomically, with the header line."""
    lines = [HEADER]
    for e in estimates:
        R = " ".join(repr(float(v)) for v in np.asarray(e.R, dtype=np.float64).reshape(-1))
        t = " ".join(repr(float(v)) for v in np.asarray(e.t, dtype=np.float64).reshape(-1))
        lines.append(f"{int(e.scene_id)},{int(e.im_id)},{int(e.obj_id)},{float(e.score)!r},{R},{t},{float(e.time)!r}")
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
