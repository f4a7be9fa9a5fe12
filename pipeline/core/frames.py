"""The one pose convention of poseforge, written down once.

Frames
------
* **canonical object frame** — origin at the object's box centroid (the centre of its
  bounding box in the canonical axes; see the README for why), forward = +x, up = +y,
  metres. The same
  axes as glTF and SAPIEN, so a canonical model written as GLB needs no extra
  rotation.
* **world frame** (scene specs) — y up, metres, gravity along -y. Identical axes
  to glTF, so ``T_world_object`` of an object resting upright is a rotation about
  +y plus a translation.
* **glTF frame** — y up, metres (the file format's own convention).
* **Blender frame** — z up, metres: Blender (x, y, z) = (x_gltf, -z_gltf, y_gltf),
  which is what Blender's glTF importer bakes into the vertices.
* **OpenCV camera frame** — x right, y down, z forward (looking direction).
* **Blender camera frame** — x right, y up, z backward (the camera looks along -z).

Units are metres everywhere except at the BOP file boundary, where lengths are
millimetres (:func:`pose_to_bop`, :func:`pose_from_bop`).

Every conversion between frames is one named function below, and each one is
tested in ``tests/test_frames.py``. Transforms are ``(4, 4) float`` matrices
mapping points of the frame after ``from`` into the frame before it:
``T_world_cam`` maps camera coordinates to world coordinates.
"""
from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError

#: (4, 4) float: glTF/world/canonical (y up) → Blender (z up). A rotation of +90° about x.
GLTF_TO_BLENDER = np.array(
    [[1.0, 0.0, 0.0, 0.0],
     [0.0, 0.0, -1.0, 0.0],
     [0.0, 1.0, 0.0, 0.0],
     [0.0, 0.0, 0.0, 1.0]]
)
#: (4, 4) float: Blender (z up) → glTF (y up).
BLENDER_TO_GLTF = GLTF_TO_BLENDER.T.copy()

#: (4, 4) float: OpenCV camera axes ↔ Blender camera axes (flip y and z; its own inverse).
OPENCV_TO_BLENDER_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])

#: Millimetres per metre (the BOP file boundary: poses, models, ``models_info``).
M_TO_MM = 1000.0


def _apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


def gltf_to_blender_points(points: np.ndarray) -> np.ndarray:
    """Points ``(n, 3)`` in glTF axes (y up) → ``(n, 3) float64`` in Blender axes (z up),
    same unit (metres in the pipeline)."""
    return _apply(GLTF_TO_BLENDER, points)


def blender_to_gltf_points(points: np.ndarray) -> np.ndarray:
    """Points ``(n, 3)`` in Blender axes (z up) → ``(n, 3) float64`` in glTF axes (y up),
    same unit."""
    return _apply(BLENDER_TO_GLTF, points)


def gltf_to_blender_transform(T: np.ndarray) -> np.ndarray:
    """A transform ``(4, 4)`` between y-up frames → the same transform between z-up frames.

    Used for object poses: ``T_world_object`` in the (y-up) world of a scene spec
    becomes Blender's ``matrix_world`` of an object whose mesh data is stored in
    Blender axes (as Blender's glTF importer stores it).
    """
    return GLTF_TO_BLENDER @ np.asarray(T, dtype=np.float64) @ BLENDER_TO_GLTF


def blender_to_gltf_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`gltf_to_blender_transform`: ``(4, 4)`` between z-up frames →
    ``(4, 4) float64`` between y-up frames (translation unit unchanged)."""
    return BLENDER_TO_GLTF @ np.asarray(T, dtype=np.float64) @ GLTF_TO_BLENDER


def opencv_camera_to_blender_matrix_world(T_world_cam: np.ndarray) -> np.ndarray:
    """``T_world_cam`` (y-up world, OpenCV camera axes) → Blender camera ``matrix_world``.

    Blender's world is z up and its camera looks along its local -z with y up.
    """
    return GLTF_TO_BLENDER @ np.asarray(T_world_cam, dtype=np.float64) @ OPENCV_TO_BLENDER_CAMERA


def blender_matrix_world_to_opencv_camera(matrix_world: np.ndarray) -> np.ndarray:
    """Blender camera ``matrix_world (4, 4)`` → ``T_world_cam (4, 4) float64`` (y-up world,
    OpenCV camera axes, metres)."""
    return BLENDER_TO_GLTF @ np.asarray(matrix_world, dtype=np.float64) @ OPENCV_TO_BLENDER_CAMERA


def light_to_blender_matrix_world(T_world_light: np.ndarray) -> np.ndarray:
    """``T_world_light`` (y-up world; the light's local axes are Blender's, looking along
    local -z) → Blender light ``matrix_world``. Only the world axes change."""
    return GLTF_TO_BLENDER @ np.asarray(T_world_light, dtype=np.float64)


def blender_camera_from_K(K: np.ndarray, width: int, height: int, sensor_width_mm: float = 36.0) -> dict:
    """Blender camera settings reproducing an OpenCV ``K (3, 3)`` (pixels) at ``width`` x
    ``height``, with pixel centres at integer coordinates.

    Returns ``sensor_fit`` (``"HORIZONTAL"``), ``sensor_width`` and ``lens`` (mm),
    ``shift_x`` / ``shift_y`` (fractions of the image width), ``pixel_aspect_x`` /
    ``pixel_aspect_y`` (both >= 1, as Blender wants; pixel width / height = fy / fx).
    """
    K = np.asarray(K, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    asp_x, asp_y = (fy / fx, 1.0) if fy >= fx else (1.0, fx / fy)
    return {
        "sensor_fit": "HORIZONTAL",
        "sensor_width": float(sensor_width_mm),
        "lens": float(fx * sensor_width_mm / width),
        "shift_x": float(-(cx - (width - 1) / 2.0) / width),
        "shift_y": float((cy - (height - 1) / 2.0) / width * (asp_y / asp_x)),
        "pixel_aspect_x": float(asp_x),
        "pixel_aspect_y": float(asp_y),
    }


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms ``(4, 4)`` or ``(n, 4, 4)`` (rotation transposed);
    same shape, ``float64``, translation in the input's unit."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def make_similarity(R: ArrayLike | None = None, scale: float = 1.0, t: ArrayLike | None = None) -> np.ndarray:
    """``(4, 4) float64`` ``[scale R | t]`` from ``R (3, 3)``, a unitless ``scale`` and
    ``t (3,)`` (identity rotation / zero translation when omitted)."""
    T = np.eye(4)
    T[:3, :3] = float(scale) * (np.eye(3) if R is None else np.asarray(R, dtype=np.float64))
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def similarity_scale(T: np.ndarray) -> float:
    """Uniform scale ``s`` (float, unitless) of a similarity ``[s R | t]`` ``(4, 4)``."""
    return float(np.cbrt(abs(np.linalg.det(np.asarray(T, dtype=np.float64)[:3, :3]))))


def invert_similarity(T: np.ndarray) -> np.ndarray:
    """Inverse ``(4, 4) float64`` of a similarity ``[s R | t]`` ``(4, 4)`` (uniform scale
    ``s > 0``)."""
    T = np.asarray(T, dtype=np.float64)
    s = similarity_scale(T)
    R = T[:3, :3] / s
    out = np.eye(4)
    out[:3, :3] = R.T / s
    out[:3, 3] = -(R.T @ T[:3, 3]) / s
    return out


def source_to_canonical_points(points: np.ndarray, T_canonical: np.ndarray) -> np.ndarray:
    """Points ``(n, 3)`` of a source model (glTF axes, source units, parts joined) → the
    canonical frame, ``(n, 3) float64`` metres, by the catalog record's ``T_canonical``
    ``(4, 4)`` (a similarity)."""
    return _apply(np.asarray(T_canonical, dtype=np.float64), points)


def canonical_to_source_points(points_m: np.ndarray, T_canonical: np.ndarray) -> np.ndarray:
    """Inverse of :func:`source_to_canonical_points`: canonical points ``(n, 3)`` m →
    ``(n, 3) float64`` in the source model's axes and units."""
    return _apply(invert_similarity(T_canonical), points_m)


#: ``‖RᵀR − I‖_F`` above which an input matrix is not taken for a rotation. float32 methods
#: are orthonormal to ~5e-8 and BOP text files (6-8 digits) to ~1e-6; a scale or shear
#: of a few tenths of a percent is already a mistake, not rounding.
ORTHONORMAL_TOL = 1e-3
#: ``max |MᵀM − I|`` up to which a matrix counts as orthonormal to float64 rounding and
#: :func:`nearest_rotation` returns it as given (snapping it would only reshuffle the
#: last bits, and exact round trips of poseforge's own files stay exact).
_ORTHONORMAL_F64 = 1e-14


def nearest_rotation(M: ArrayLike) -> np.ndarray:
    """The rotation nearest to each ``M (..., 3, 3)`` in the Frobenius norm, ``(..., 3, 3)
    float64``: ``U diag(1, 1, det(U Vᵀ)) Vᵀ`` from the SVD ``M = U S Vᵀ`` (for ``det M > 0``
    the orthogonal polar factor of ``M``).

    Torch methods write float32 poses, orthonormal only to ~5e-8; metrics whose algebra
    assumes unit, orthogonal axes (the exact box IoU) need them orthonormal to rounding.
    Matrices already orthonormal to float64 rounding come back unchanged, and so do
    non-finite ones (NaN stays NaN).
    """
    M = np.asarray(M, dtype=np.float64)
    gram = np.swapaxes(M, -1, -2) @ M
    with np.errstate(invalid="ignore"):
        ok = np.all(np.abs(gram - np.eye(3)) <= _ORTHONORMAL_F64, axis=(-2, -1)) & (np.linalg.det(M) > 0)
    bad = ~ok & np.all(np.isfinite(M), axis=(-2, -1))
    out = M.copy()
    if not np.any(bad):
        return out
    U, _, Vt = np.linalg.svd(M[bad])
    # The smallest singular direction flips when M is a reflection (never a det -1 result).
    U[..., :, 2] *= np.sign(np.linalg.det(U @ Vt))[..., None]
    out[bad] = U @ Vt
    return out


def snap_rotation(R: ArrayLike, where: str, path: str | os.PathLike | None) -> np.ndarray:
    """An input rotation ``R (3, 3)`` validated and snapped: the nearest rotation
    (:func:`nearest_rotation`, ``(3, 3) float64``) when ``R`` is finite, orthonormal within
    :data:`ORTHONORMAL_TOL` (``‖RᵀR − I‖_F``) and not a reflection; otherwise an
    :class:`~pipeline.core.errors.InputError` naming ``path`` and ``where`` (the row or target).

    The one gate of every rotation poseforge reads (predictions, pairs, BOP results and
    GT, bridge imports, external methods), so float32 outputs score exactly.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise InputError(f"{where}: R must be 3x3, got shape {R.shape}", path)
    if not np.all(np.isfinite(R)):
        raise InputError(f"{where}: R has non-finite values", path)
    dev = float(np.linalg.norm(R.T @ R - np.eye(3)))
    if dev > ORTHONORMAL_TOL:
        raise InputError(f"{where}: R is not orthonormal (|R^T R - I| = {dev:.3g} > {ORTHONORMAL_TOL:g})", path)
    det = float(np.linalg.det(R))
    if det <= 0:
        raise InputError(f"{where}: R is a reflection (det = {det:.3g})", path)
    return nearest_rotation(R)


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``R (3, 3)``, ``t (3,)`` → ``(4, 4) float64`` (translation unit unchanged)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def object_pose_in_camera(T_world_cam: np.ndarray, T_world_object: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of an object in the OpenCV camera frame: ``R (3, 3) float64``, ``t (3,) float64``
    metres, from ``T_world_cam (4, 4)`` and ``T_world_object (4, 4)`` (metres).

    ``x_cam = R @ x_object + t`` — the BOP ``cam_R_m2c`` / ``cam_t_m2c`` convention
    (before the mm conversion of :func:`pose_to_bop`).
    """
    T_cam_obj = invert_transform(T_world_cam) @ np.asarray(T_world_object, dtype=np.float64)
    return T_cam_obj[:3, :3].copy(), T_cam_obj[:3, 3].copy()


def pose_to_bop(R: np.ndarray, t_m: np.ndarray) -> tuple[list[float], list[float]]:
    """``R (3, 3)``, ``t (3,)`` metres → BOP's ``cam_R_m2c`` (9 floats, row-major) and
    ``cam_t_m2c`` (3 floats, mm)."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t_m, dtype=np.float64).reshape(3) * M_TO_MM
    return [float(v) for v in R.reshape(-1)], [float(v) for v in t]


def pose_from_bop(R_flat, t_mm) -> tuple[np.ndarray, np.ndarray]:
    """BOP ``cam_R_m2c`` (9 floats, row-major) and ``cam_t_m2c`` (3 floats, mm) →
    ``R (3, 3) float64``, ``t (3,) float64`` metres."""
    R = np.asarray(R_flat, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t_mm, dtype=np.float64).reshape(3) / M_TO_MM
    return R, t


def canonical_points_to_bop_model(points_m: np.ndarray) -> np.ndarray:
    """Canonical-frame points ``(n, 3)`` in metres → BOP model points ``(n, 3) float64`` mm.

    BOP models share the canonical axes (the model frame *is* the canonical frame);
    only the unit changes.
    """
    return np.asarray(points_m, dtype=np.float64) * M_TO_MM


def bop_model_points_to_canonical(points_mm: np.ndarray) -> np.ndarray:
    """BOP model points ``(n, 3)`` mm → canonical-frame points ``(n, 3) float64`` metres."""
    return np.asarray(points_mm, dtype=np.float64) / M_TO_MM


def look_at_opencv(
    eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 1.0, 0.0)
) -> np.ndarray:
    """``T_world_cam`` ``(4, 4) float64`` of an OpenCV camera at ``eye (3,)`` looking at
    ``target (3,)`` (world metres); ``up (3,)``: a world direction (default +y).

    The image's "up" (−y of the camera) is as close to ``up`` as the view direction
    allows; when looking straight along ``up`` the world +x/−z is used instead so the
    result is always defined.
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([0.0, 0.0, -1.0]))
        if np.linalg.norm(x) < 1e-9:
            x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def project_points(K: np.ndarray, points_cam: np.ndarray) -> np.ndarray:
    """OpenCV pinhole projection of camera-frame points ``(n, 3)`` (any unit, z > 0) with
    ``K (3, 3)`` px → pixels ``(n, 2) float64``.

    Pixel centres are at integer coordinates (BOP and OpenCV convention).
    """
    P = np.asarray(points_cam, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T
    return P[:, :2] / P[:, 2:3]
