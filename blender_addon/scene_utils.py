"""bpy helpers shared by the executor (:mod:`.executor`) and the IR renderer (:mod:`.ir`).

This module sits below both (it imports neither), so the executor can call the IR
renderer and the IR renderer can set up cameras the same way without an import circle.
"""
import os

import numpy as np
from mathutils import Matrix

from pipeline.core import frames

#: The camera sensor width (mm); any value works, only lens / sensor_width matters.
SENSOR_WIDTH_MM = 36.0


def blender_matrix(T) -> Matrix:
    """A ``mathutils.Matrix`` of ``T: (4, 4)`` (any array-like of floats, metres)."""
    return Matrix([list(map(float, row)) for row in np.asarray(T, dtype=np.float64)])


def camera_from_K(cam_data, render, K, width: int, height: int) -> None:
    """Set a Blender camera and the render resolution from an OpenCV ``K (3, 3)``
    (pixels; fx != fy becomes a pixel aspect, an off-centre principal point a lens
    shift — :func:`pipeline.core.frames.blender_camera_from_K`)."""
    c = frames.blender_camera_from_K(K, width, height, SENSOR_WIDTH_MM)
    render.resolution_x, render.resolution_y = int(width), int(height)
    render.resolution_percentage = 100
    render.pixel_aspect_x, render.pixel_aspect_y = c["pixel_aspect_x"], c["pixel_aspect_y"]
    cam_data.type = "PERSP"
    for key in ("sensor_fit", "sensor_width", "lens", "shift_x", "shift_y"):
        setattr(cam_data, key, c[key])


def ram_dir() -> "str | None":
    """A RAM-backed folder for passes read back at once (``/dev/shm`` where present,
    else ``None``: the system's temporary folder)."""
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


def render_border(render, roi, width: int, height: int) -> None:
    """Limit the next renders to the pixel box ``roi = (x0, y0, x1, y1)`` (exclusive
    upper bounds, row 0 at the top; :func:`pipeline.geometry.raycast.projected_bbox`) of a
    ``width`` x ``height`` image, or to the whole image for ``None``. The image keeps its
    size (no crop): pixels outside the box stay empty, those inside are rendered exactly
    as in a full render."""
    if roi is None:
        render.use_border = False
        return
    x0, y0, x1, y1 = roi
    render.use_border, render.use_crop_to_border = True, False
    # Blender's border is in fractions of the image, y from the bottom
    render.border_min_x, render.border_max_x = x0 / width, x1 / width
    render.border_min_y, render.border_max_y = 1.0 - y1 / height, 1.0 - y0 / height
