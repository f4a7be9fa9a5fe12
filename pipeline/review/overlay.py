"""Overlay geometry of the review viewport, as plain arrays (drawn by
``blender_addon/ui/overlay.py`` with gpu/blf, and by ``blender_addon/ui/preview.py`` as
scene objects): the canonical axes, the bounding box with its size, the symmetry axes
with a glyph per order, and the benchmark camera ring (:mod:`.ring`).

Everything is built in the canonical frame (glTF axes: forward +x, up +y, metres) and
converted to Blender axes (z up) once, at the end of :func:`overlay_geometry`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..core.frames import gltf_to_blender_points
from ..core.symmetry import AXES, parse_symmetry

#: RGBA per overlay layer (canonical x/y/z follow Blender's red/green/blue axis colours).
OVERLAY_COLORS = {
    "axis_x": (0.95, 0.25, 0.25, 1.0),
    "axis_y": (0.35, 0.85, 0.25, 1.0),
    "axis_z": (0.3, 0.5, 1.0, 1.0),
    "bbox": (1.0, 0.85, 0.2, 1.0),
    "symmetry": (0.95, 0.4, 0.95, 1.0),
    "ring": (0.3, 0.9, 0.9, 1.0),
    "candidates": (0.3, 0.9, 0.9, 0.35),
}
#: Glyph of each symmetry order: a 2-fold axis is an ellipse (lens), a 4-fold one a
#: square, a continuous one a circle (the crystallographic symbols).
ORDER_GLYPHS = {"half": "ellipse", "quarter": "square", "any": "circle"}
ORDER_TEXT = {"half": "C2", "quarter": "C4", "any": "C∞"}
AXIS_LABELS = {"x": "+x forward", "y": "+y up", "z": "+z"}
_E = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


@dataclass
class OverlayGeometry:
    """Everything the review overlay draws, in Blender world axes (z up), metres.

    ``segments``: layer → ``(n, 2, 3)`` line segments; ``points``: layer → ``(n, 3)``;
    ``labels``: ``[(layer, position (3,), text)]``; ``colors``: layer → RGBA.
    """

    segments: dict
    points: dict
    labels: list
    colors: dict = field(default_factory=lambda: dict(OVERLAY_COLORS))


def _arrow(tip_dir: np.ndarray, side_dir: np.ndarray, length: float) -> np.ndarray:
    """Shaft plus a two-stroke head: ``(3, 2, 3)``."""
    tip = tip_dir * length
    back = tip - tip_dir * 0.08 * length
    return np.array([[np.zeros(3), tip], [tip, back + side_dir * 0.04 * length], [tip, back - side_dir * 0.04 * length]])


def axes_segments(length: float) -> dict:
    """Canonical axes from the origin, ``length`` m, with arrow heads: layer → ``(3, 2, 3)``."""
    side = {"x": _E["y"], "y": _E["x"], "z": _E["y"]}
    return {f"axis_{a}": _arrow(_E[a], side[a], length) for a in AXES}


def box_segments(extents: np.ndarray, centre: np.ndarray = np.zeros(3)) -> np.ndarray:
    """The 12 edges ``(12, 2, 3)`` of an axis-aligned box of ``extents (3,)`` about ``centre``."""
    h = np.asarray(extents, dtype=np.float64) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(corners[i] != corners[j]) == 1]
    pts = corners * h + np.asarray(centre, dtype=np.float64)
    return np.array([[pts[i], pts[j]] for i, j in edges])


def _loop(points: np.ndarray) -> np.ndarray:
    return np.stack([points, np.roll(points, -1, axis=0)], axis=1)


def glyph_segments(order: str, centre: np.ndarray, u: np.ndarray, v: np.ndarray, radius: float) -> np.ndarray:
    """Closed glyph for a symmetry ``order`` (:data:`ORDER_GLYPHS`) in the plane spanned by
    unit vectors ``u``, ``v`` at ``centre``: ``(n, 2, 3)``."""
    shape = ORDER_GLYPHS[order]
    if shape == "square":
        t = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * radius * 0.75
    else:
        ang = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
        t = np.stack([np.cos(ang), np.sin(ang) * (0.45 if shape == "ellipse" else 1.0)], axis=1) * radius
    return _loop(centre + t[:, :1] * u + t[:, 1:] * v)


def symmetry_segments(symmetry, extents: np.ndarray) -> tuple[np.ndarray, list]:
    """Dashed symmetry axes through the origin, reaching past the box, each with the glyph
    of its order at the + end. Returns segments ``(n, 2, 3)`` and labels (canonical frame)."""
    extents = np.asarray(extents, dtype=np.float64)
    if symmetry is None:  # a free rotation: the label is detected again on save
        return np.zeros((0, 2, 3)), [("symmetry", np.zeros(3), "symmetry: detected again on save")]
    sym = parse_symmetry(symmetry)
    scale = float(extents.max())
    segs, labels = [], []
    for a in AXES:
        order = sym.axes[a]
        if order == "none":
            continue
        i = AXES.index(a)
        reach = extents[i] / 2.0 + 0.25 * scale
        ends = np.linspace(-reach, reach, 16)  # 15 intervals, every other drawn: a dashed line
        segs.extend([[_E[a] * ends[k], _E[a] * ends[k + 1]] for k in range(0, 15, 2)])
        u, v = (_E[b] for b in AXES if b != a)
        tip = _E[a] * reach
        segs.extend(glyph_segments(order, tip, u, v, 0.1 * scale))
        labels.append(("symmetry", tip + _E[a] * 0.05 * scale, f"{ORDER_TEXT[order]} about {a}"))
    if not labels:
        labels.append(("symmetry", np.array([0.0, 0.0, 0.0]), "no symmetry"))
    return np.array(segs).reshape(-1, 2, 3), labels


def camera_segments(T_obj_cam: np.ndarray, size: float) -> np.ndarray:
    """Small frusta ``(k * 9, 2, 3)`` of OpenCV cameras ``T_obj_cam (k, 4, 4)`` (camera →
    canonical frame): four rays from the centre, the image rectangle at depth ``size``, and
    a tick on the image's top edge (−y of the camera) so the roll is visible."""
    segs = []
    for T in np.asarray(T_obj_cam, dtype=np.float64).reshape(-1, 4, 4):
        c, x, y, z = T[:3, 3], T[:3, 0], T[:3, 1], T[:3, 2]
        corners = [c + size * (z + sx * 0.5 * x + sy * 0.375 * y) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        segs.extend([[c, k] for k in corners])
        segs.extend(_loop(np.array(corners)))
        top = c + size * (z - 0.375 * y)
        segs.append([top, top - size * 0.2 * y])
    return np.array(segs).reshape(-1, 2, 3)


def size_text(extents: ArrayLike) -> str:
    """``"0.120 × 0.080 × 0.050 m (x × y × z)"`` for ``extents (3,)`` m."""
    return " × ".join(f"{v:.3f}" for v in np.asarray(extents, dtype=np.float64)) + " m (x × y × z)"


def overlay_geometry(
    extents: np.ndarray,
    symmetry="none",
    camera_poses: np.ndarray | None = None,
    candidate_positions: np.ndarray | None = None,
    box_centre: np.ndarray = np.zeros(3),
) -> OverlayGeometry:
    """What the review overlay draws for a model of box ``extents (3,)`` m (canonical
    axes, box centred at ``box_centre``, the origin after a save) with ``symmetry``.

    ``camera_poses (k, 4, 4)``: the kept benchmark views as ``T_obj_cam`` (OpenCV camera →
    canonical frame), drawn as frusta numbered 1..k; ``candidate_positions (m, 3)``: all
    candidate camera centres, drawn as points. The axes are 0.9 × the longest side long
    (at least 5 cm), so they reach out of the box and stay readable. Everything is built
    in the canonical frame and converted to Blender axes once, here.
    """
    extents = np.asarray(extents, dtype=np.float64).reshape(3)
    scale = max(float(extents.max()), 1e-6)
    length = max(0.9 * scale, 0.05)
    segments = axes_segments(length)
    labels = [(f"axis_{a}", _E[a] * length * 1.08, AXIS_LABELS[a]) for a in AXES]
    segments["bbox"] = box_segments(extents, box_centre)
    top_corner = np.asarray(box_centre, dtype=np.float64) + extents / 2.0
    labels.append(("bbox", top_corner, size_text(extents)))
    segments["symmetry"], sym_labels = symmetry_segments(symmetry, extents)
    labels.extend(sym_labels)
    points = {}
    if camera_poses is not None and len(camera_poses):
        poses = np.asarray(camera_poses, dtype=np.float64).reshape(-1, 4, 4)
        distance = float(np.median(np.linalg.norm(poses[:, :3, 3], axis=1)))
        segments["ring"] = camera_segments(poses, 0.12 * distance)
        labels.extend(("ring", T[:3, 3] - T[:3, 2] * 0.04 * distance, str(k + 1)) for k, T in enumerate(poses))
    if candidate_positions is not None and len(candidate_positions):
        points["candidates"] = np.asarray(candidate_positions, dtype=np.float64).reshape(-1, 3)
    # canonical (glTF axes) → Blender axes, once
    segments = {k: gltf_to_blender_points(v.reshape(-1, 3)).reshape(-1, 2, 3) for k, v in segments.items() if len(v)}
    points = {k: gltf_to_blender_points(v) for k, v in points.items()}
    labels = [(layer, gltf_to_blender_points(np.asarray(p).reshape(1, 3))[0], text) for layer, p, text in labels]
    return OverlayGeometry(segments=segments, points=points, labels=labels)
