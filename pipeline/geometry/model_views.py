"""Canonical views of a model: front, side and top, ray cast and shaded, axes drawn.

What a person (the review sheets, :mod:`pipeline.review.sheet`) and a vision model (the
``--orient-cmd`` proposers, :mod:`pipeline.assets.orient_cmd`) look at; it sits below
both packages so neither imports the other. No Blender: Embree ray casts
(:class:`pipeline.geometry.raycast.RaycastScene`) Lambert-shaded by the face normals, drawn with PIL.

Views (:data:`VIEWS`, OpenCV cameras on a canonical axis, looking at the origin from
:data:`CAMERA_DISTANCE` bounding radii, so nearly orthographic): ``front`` from +x (the
object faces the viewer, +y up the image, +z to the left), ``side`` from +z (+x forward
to the right), ``top`` from +y (+x forward up the image, +z to the right). Axes: red +x
forward, green +y up, blue +z; one pointing at the viewer is drawn as a dot in a
circle, one pointing away as a cross in a circle.
"""
from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

#: Camera distance from the canonical origin, in bounding radii (half the box diagonal):
#: far enough that the views are nearly orthographic.
CAMERA_DISTANCE = 20.0
#: The bounding sphere fills this share of a view's half width.
FILL = 0.9
#: Background (RGB) and axis colours (x, y, z) of the drawings.
BACKGROUND = (32, 32, 36)
AXIS_RGB = ((230, 40, 40), (40, 200, 40), (60, 110, 255))
#: Direction the light travels in the camera frame (from the upper left, behind the viewer).
LIGHT_DIRECTION = np.array([0.35, 0.45, 1.0]) / np.linalg.norm([0.35, 0.45, 1.0])
#: Axis arrows, as a share of the bounding radius.
AXIS_LENGTH = 0.75


@dataclass(frozen=True)
class View:
    """A canonical view: the camera on ``eye_axis (3,)`` (unit, canonical frame) looking at
    the origin, with ``image_up (3,)`` up the image."""

    name: str
    eye_axis: tuple[float, float, float]
    image_up: tuple[float, float, float]


VIEWS = (View("front", (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
         View("side", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
         View("top", (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)))


@dataclass(frozen=True)
class RenderedView:
    """One view of a model: ``image (h, w, 3) uint8`` RGB (shaded model, axes drawn),
    ``mask (h, w) bool`` where the model is, the camera ``K (3, 3)`` px and
    ``T_world_cam (4, 4)`` (canonical frame, metres, OpenCV axes)."""

    view: View
    image: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray

    def camera_dict(self) -> dict:
        """``{"name", "K", "T_world_cam"}`` (JSON-ready; the frame is the canonical one, m)."""
        return {"name": self.view.name, "K": self.K.tolist(), "T_world_cam": self.T_world_cam.tolist()}


def bounding_radius(points: np.ndarray) -> float:
    """Radius (m) of the sphere about the origin that holds the box of ``points (n, 3)``
    (half its diagonal when the box is centred, as canonical models are)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return max(float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi)))), 1e-9)


def view_camera(view: View, radius: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """``(K (3, 3), T_world_cam (4, 4))`` of ``view`` for a model of bounding ``radius`` (m)
    in a ``size`` x ``size`` image."""
    from ..core.frames import look_at_opencv

    d = CAMERA_DISTANCE * radius
    # the sphere's silhouette half-angle is asin(r / d)
    f = FILL * 0.5 * size / np.tan(np.arcsin(1.0 / CAMERA_DISTANCE))
    c = (size - 1) / 2.0
    K = np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])
    return K, look_at_opencv(d * np.asarray(view.eye_axis), np.zeros(3), view.image_up)


def render_views(mesh: trimesh.Trimesh, size: int = 160, views: Iterable[View] = VIEWS,
                 draw_axes: bool = True) -> list[RenderedView]:
    """The views of ``mesh`` (canonical frame, metres), Lambert-shaded by the face normals
    (:data:`LIGHT_DIRECTION`), with the canonical axes drawn unless ``draw_axes`` is ``False``."""
    from .raycast import RaycastScene

    scene = RaycastScene([mesh])
    radius = bounding_radius(np.asarray(mesh.vertices, dtype=np.float64))
    out = []
    for view in views:
        K, T = view_camera(view, radius, size)
        res = scene.render(K, T, size, size, with_normals=True)
        mask = res.depth > 0
        assert res.normal_cam is not None  # asked for
        light = np.clip(-(res.normal_cam @ LIGHT_DIRECTION), 0.0, 1.0)
        image = np.empty((size, size, 3), dtype=np.uint8)
        image[:] = BACKGROUND
        grey = (60 + 195 * light[mask]).astype(np.uint8)
        image[mask] = grey[:, None]
        if draw_axes:
            image = _draw_axes(image, K, T, AXIS_LENGTH * radius)
        out.append(RenderedView(view=view, image=image, mask=mask, K=K, T_world_cam=T))
    return out


def label_font(size: int = 12):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


def _draw_axes(image: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, length: float) -> np.ndarray:
    """``image`` with the canonical axes from the origin, ``length`` m each, projected."""
    from PIL import Image, ImageDraw

    from ..core.frames import invert_transform, project_points

    T_cam_world = invert_transform(T_world_cam)
    pts = np.vstack([np.zeros(3), length * np.eye(3)])
    cam = pts @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    px = project_points(K, cam)
    pil = Image.fromarray(image)
    draw = ImageDraw.Draw(pil)
    font = label_font(11)
    o = px[0]
    for k, name in enumerate(("+x", "+y", "+z")):
        tip = px[k + 1]
        colour = AXIS_RGB[k]
        if np.linalg.norm(tip - o) < 4.0:  # along the view: towards (dot) or away (cross)
            r = 6
            draw.ellipse([o[0] - r, o[1] - r, o[0] + r, o[1] + r], outline=colour, width=2)
            if cam[k + 1, 2] < cam[0, 2]:
                draw.ellipse([o[0] - 2, o[1] - 2, o[0] + 2, o[1] + 2], fill=colour)
            else:
                draw.line([o[0] - 4, o[1] - 4, o[0] + 4, o[1] + 4], fill=colour, width=2)
                draw.line([o[0] - 4, o[1] + 4, o[0] + 4, o[1] - 4], fill=colour, width=2)
            draw.text((o[0] + r + 2, o[1] - r - 10), name, fill=colour, font=font)
            continue
        draw.line([tuple(o), tuple(tip)], fill=colour, width=2)
        u = (tip - o) / np.linalg.norm(tip - o)
        n = np.array([-u[1], u[0]])
        head = [tuple(tip), tuple(tip - 7 * u + 4 * n), tuple(tip - 7 * u - 4 * n)]
        draw.polygon(head, fill=colour)
        draw.text(tuple(tip + 6 * u - np.array([6.0, 6.0])), name, fill=colour, font=font)
    return np.asarray(pil)


def write_view_pngs(mesh: trimesh.Trimesh, out_dir: str | os.PathLike, size: int = 256) -> list[dict]:
    """Write the three views of ``mesh`` (canonical frame, m) as ``<out_dir>/<view>.png``;
    returns ``[{"name", "path", "K", "T_world_cam"}]`` (see :class:`RenderedView`)."""
    from PIL import Image

    from ..core.io_utils import atomic_path

    out = []
    for rv in render_views(mesh, size):
        path = Path(out_dir) / f"{rv.view.name}.png"
        with atomic_path(path) as tmp:
            Image.fromarray(rv.image).save(tmp, format="PNG")
        out.append({**rv.camera_dict(), "path": str(path)})
    return out
