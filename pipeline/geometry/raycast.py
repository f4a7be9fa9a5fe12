"""CPU ray casting of posed meshes through a pinhole camera (Embree via trimesh/embreex).

The independent geometry oracle of poseforge: dataset validation, VSD's model depth
renders, the D415 model's shadow tests and occluder planning all use it, never Blender.

Rays go through pixel centres (integer pixel coordinates, OpenCV/BOP convention), so a
ray-cast depth map is directly comparable with Blender's 1-spp box-filtered
ground-truth passes.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from ..core.frames import invert_transform


@dataclass
class RaycastResult:
    """``depth``: ``(h, w) float`` planar z in the camera frame (units of the inputs),
    0 where no surface is hit. ``instance``: ``(h, w) int32`` id of the nearest surface's
    mesh (0 = none). ``normal_cam``: ``(h, w, 3)`` unit face normals in the camera frame
    (zeros where no hit), only when asked for."""

    depth: np.ndarray
    instance: np.ndarray
    normal_cam: np.ndarray | None = None


def pixel_rays(K: np.ndarray, width: int, height: int, roi: Sequence[int] | None = None):
    """Unit-less ray directions ``(n, 3)`` (camera frame, z = 1) through pixel centres,
    and their pixel coordinates ``(n,)`` rows, ``(n,)`` columns. ``roi`` =
    ``(x0, y0, x1, y1)`` (exclusive upper bounds) limits the rays to a box."""
    x0, y0, x1, y1 = (0, 0, width, height) if roi is None else roi
    x0, y0 = max(0, int(x0)), max(0, int(y0))
    x1, y1 = min(width, int(x1)), min(height, int(y1))
    vv, uu = np.mgrid[y0:y1, x0:x1]
    uu = uu.reshape(-1).astype(np.float64)
    vv = vv.reshape(-1).astype(np.float64)
    Kinv = np.linalg.inv(np.asarray(K, dtype=np.float64))
    pix = np.stack([uu, vv, np.ones_like(uu)], axis=1)
    dirs = pix @ Kinv.T
    return dirs, vv.astype(np.int64), uu.astype(np.int64)


def release_mesh(mesh: trimesh.Trimesh) -> None:
    """Free now everything a mesh that is no longer used holds: its arrays, its caches
    (normals, bounds) and the Embree BVH of its intersector. A trimesh refers to itself
    (its intersector and visuals point back at it), so reference counting never frees
    it and only the cyclic garbage collector does — which may run only after many more
    such meshes, so a planner that builds and drops one large mesh per placement it
    tries would hold them all. The mesh is unusable afterwards."""
    mesh.__dict__.clear()


class RaycastScene:
    """A set of meshes placed in a common frame, ready to be rendered from any camera.

    ``meshes``: list of :class:`trimesh.Trimesh`; ``transforms``: ``(n, 4, 4)`` mesh →
    scene frame; ``ids``: the value each mesh writes into ``instance`` (default 1..n).
    The combined mesh and its Embree BVH are built once. ``part_transforms (m, 4, 4)`` and
    ``part_bounds (m, 2, 3)`` keep each mesh's placement and its axis-aligned bounds in its
    own frame (an oriented box per part, for cheap conservative culling of rays).
    """

    def __init__(self, meshes: Sequence[trimesh.Trimesh], transforms=None, ids: Sequence[int] | None = None):
        if transforms is None:
            transforms = [np.eye(4)] * len(meshes)
        ids = list(range(1, len(meshes) + 1)) if ids is None else list(ids)
        if not (len(meshes) == len(transforms) == len(ids)):
            raise ValueError("meshes, transforms and ids must have the same length")
        verts, faces, face_ids = [], [], []
        part_transforms, part_bounds = [], []
        offset = 0
        for mesh, T, i in zip(meshes, transforms, ids):
            T = np.asarray(T, dtype=np.float64)
            v = np.asarray(mesh.vertices, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
            f = np.asarray(mesh.faces, dtype=np.int64) + offset
            verts.append(v)
            faces.append(f)
            face_ids.append(np.full(len(f), i, dtype=np.int32))
            offset += len(v)
            if len(f):
                part_transforms.append(T)
                part_bounds.append(np.asarray(mesh.bounds, dtype=np.float64))
        self.part_transforms = np.array(part_transforms, dtype=np.float64).reshape(-1, 4, 4)
        self.part_bounds = np.array(part_bounds, dtype=np.float64).reshape(-1, 2, 3)
        if offset == 0:
            self.mesh = None
            self.face_ids = np.zeros(0, dtype=np.int32)
            return
        self.mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
        self.face_ids = np.concatenate(face_ids)
        self._intersector = self.mesh.ray  # embreex-backed when installed

    def render(
        self,
        K: np.ndarray,
        T_world_cam: np.ndarray,
        width: int,
        height: int,
        roi: Sequence[int] | None = None,
        with_normals: bool = False,
    ) -> RaycastResult:
        """Render planar depth and instance ids from an OpenCV camera.

        ``K``: ``(3, 3)``; ``T_world_cam``: ``(4, 4)`` camera → scene frame (OpenCV
        axes); ``roi``: optional ``(x0, y0, x1, y1)`` pixel box; pixels outside it are 0.
        """
        depth = np.zeros((height, width), dtype=np.float64)
        inst = np.zeros((height, width), dtype=np.int32)
        normals = np.zeros((height, width, 3), dtype=np.float64) if with_normals else None
        if self.mesh is None:
            return RaycastResult(depth, inst, normals)
        dirs_cam, rows, cols = pixel_rays(K, width, height, roi)
        if len(dirs_cam) == 0:
            return RaycastResult(depth, inst, normals)
        T = np.asarray(T_world_cam, dtype=np.float64)
        R, c = T[:3, :3], T[:3, 3]
        dirs = dirs_cam @ R.T
        origins = np.broadcast_to(c, dirs.shape)
        locations, index_ray, index_tri = self._intersector.intersects_location(
            origins, dirs, multiple_hits=False
        )
        if len(index_ray):
            pts_cam = (locations - c) @ R  # world → camera: R^T (p - c)
            depth[rows[index_ray], cols[index_ray]] = pts_cam[:, 2]
            inst[rows[index_ray], cols[index_ray]] = self.face_ids[index_tri]
            if normals is not None:  # allocated exactly when with_normals
                n_cam = self.mesh.face_normals[index_tri] @ R
                normals[rows[index_ray], cols[index_ray]] = n_cam
        return RaycastResult(depth, inst, normals)

    def release(self) -> None:
        """Free the combined mesh and its BVH now (:func:`release_mesh`); the scene is
        unusable afterwards. The meshes it was built from are untouched (it copied them)."""
        if self.mesh is not None:
            release_mesh(self.mesh)
            self.mesh = None
            del self._intersector


def render_model_depth(
    mesh: trimesh.Trimesh,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    width: int,
    height: int,
    roi: Sequence[int] | None = None,
    scene: RaycastScene | None = None,
) -> np.ndarray:
    """Depth ``(h, w)`` of one model at pose ``x_cam = R x + t`` (BOP convention, units
    of ``mesh`` and ``t``), 0 where the model is not seen. Pass a prebuilt ``scene`` (the
    model in its own frame) to reuse its BVH across poses."""
    if scene is None:
        scene = RaycastScene([mesh])
    T_cam_model = np.eye(4)
    T_cam_model[:3, :3] = np.asarray(R, dtype=np.float64)
    T_cam_model[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    # The model frame is the scene frame, so the camera sits at inv(T_cam_model).
    return scene.render(K, invert_transform(T_cam_model), width, height, roi=roi).depth


def projected_bbox(K: np.ndarray, R: np.ndarray, t: np.ndarray, points: np.ndarray, width: int, height: int, margin: int = 2):
    """Pixel box ``(x0, y0, x1, y1)`` (exclusive) that contains the projection of
    ``points (n, 3)`` at pose R, t, clipped to the image; ``None`` when behind the camera."""
    P = np.asarray(points, dtype=np.float64) @ np.asarray(R).T + np.asarray(t).reshape(3)
    if np.any(P[:, 2] <= 1e-9):
        return (0, 0, width, height) if np.any(P[:, 2] > 1e-9) else None
    uv = P[:, :2] / P[:, 2:3] @ np.asarray(K)[:2, :2].T + np.asarray(K)[:2, 2]
    x0 = int(np.floor(uv[:, 0].min())) - margin
    y0 = int(np.floor(uv[:, 1].min())) - margin
    x1 = int(np.ceil(uv[:, 0].max())) + margin + 1
    y1 = int(np.ceil(uv[:, 1].max())) + margin + 1
    return (max(0, x0), max(0, y0), min(width, x1), min(height, y1))
