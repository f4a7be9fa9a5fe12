"""Ground truth by Embree ray casting of the spec's meshes at pixel centres — the
executor's ``--ground-truth raycast`` path (no Cycles ground-truth renders).

Measured against the Cycles passes on the same 640x480 benchmark frames
(``bench/bench_floor.py``): depth within a micrometre (median) on pixels both give the
same id, a handful of silhouette pixels per million differing, at a tenth of the cost
on one core — and no renderer session at all, so the device that renders RGB never
touches ground truth.
"""
from __future__ import annotations

import json
from collections import OrderedDict

import numpy as np

from ..core.frames import invert_transform
from ..geometry.raycast import RaycastScene, projected_bbox
from ..geometry.spec_geometry import object_mesh, raycast_scene_for_spec
from ..scene.scene_spec import SceneSpec


class SpecRaycaster:
    """The ray-cast scenes of one spec's static content (its objects and support), built
    once and rendered from the camera of any spec with the same
    :func:`~pipeline.scene.scene_spec.static_content_key` (the views of one scene): every
    object with the support, and each target alone (built when first asked for).

    ``alone``: a :class:`TargetScenes` shared between raycasters, so a target placed the
    same way in several scenes (a benchmark object's views, each with its own occluder)
    is built once."""

    def __init__(self, spec: SceneSpec, alone: TargetScenes | None = None) -> None:
        self.scene = raycast_scene_for_spec(spec)
        self._shared = alone
        self._alone: dict[int, RaycastScene] = {}  # this scene's targets (all kept while it is used)

    def _target_alone(self, obj) -> RaycastScene:
        key = int(obj.instance_id)
        if key not in self._alone:
            self._alone[key] = TargetScenes.build(obj) if self._shared is None else self._shared.get(obj)
        return self._alone[key]

    def ground_truth(self, spec: SceneSpec, amodal: bool = True) -> tuple:
        """``(depth, instance, amodal_depths)`` of ``spec`` seen by its camera
        (:func:`raycast_ground_truth`); ``spec`` must have this raycaster's static content."""
        cam = spec.camera
        K, T = np.asarray(cam.K, dtype=np.float64), np.asarray(cam.T_world_cam, dtype=np.float64)
        w, h = cam.width, cam.height
        res = self.scene.render(K, T, w, h)
        depth = res.depth.astype(np.float32)
        instance = np.where(depth > 0, res.instance, 0).astype(np.float32)
        alone = {}
        if amodal:
            for obj in spec.targets:
                scene = self._target_alone(obj)
                roi = _roi_of(scene, K, T, w, h)
                d = np.zeros((h, w)) if roi is None else scene.render(K, T, w, h, roi=roi).depth
                alone[int(obj.instance_id)] = d.astype(np.float32)
        return depth, instance, alone


class TargetScenes:
    """Ray-cast scenes of single objects, each with its instance id, keyed by what they
    are made of (source, mesh, primitive shape and size, pose, id: nothing else changes
    the hits); the ``size`` most recently used are kept (a raycaster holds its own scene's
    targets besides)."""

    def __init__(self, size: int = 8) -> None:
        self.size = max(1, int(size))
        self._scenes: OrderedDict[str, RaycastScene] = OrderedDict()

    @staticmethod
    def key(obj) -> str:
        return json.dumps([obj.source, obj.mesh_path, obj.shape, obj.size, obj.T_world_object, int(obj.instance_id)],
                          allow_nan=False)

    @staticmethod
    def build(obj) -> RaycastScene:
        return RaycastScene([object_mesh(obj)], [np.asarray(obj.T_world_object, dtype=np.float64)], [obj.instance_id])

    def get(self, obj) -> RaycastScene:
        """The scene of ``obj`` alone (built on first use)."""
        key = self.key(obj)
        scene = self._scenes.get(key)
        if scene is None:
            scene = self._scenes[key] = self.build(obj)
            while len(self._scenes) > self.size:
                self._scenes.popitem(last=False)
        self._scenes.move_to_end(key)
        return scene


def _roi_of(scene: RaycastScene, K: np.ndarray, T_world_cam: np.ndarray, w: int, h: int):
    """The pixel box ``(x0, y0, x1, y1)`` outside which no ray can meet ``scene`` (the
    projection of its parts' bounding boxes, :func:`~pipeline.geometry.raycast.projected_bbox`;
    the whole image when a box reaches behind the camera), or ``None`` when it lies behind
    it: rays elsewhere hit nothing, so casting only these gives the same image."""
    if len(scene.part_bounds) == 0:
        return None
    corners = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(8, 3)
    pts = np.concatenate([
        scene.part_bounds[k][corners, np.arange(3)] @ scene.part_transforms[k][:3, :3].T + scene.part_transforms[k][:3, 3]
        for k in range(len(scene.part_bounds))])
    T_cam_world = invert_transform(np.asarray(T_world_cam, dtype=np.float64))
    return projected_bbox(K, T_cam_world[:3, :3], T_cam_world[:3, 3], pts, w, h)


def raycast_ground_truth(spec: SceneSpec, amodal: bool = True) -> tuple:
    """``(depth, instance, amodal_depths)`` of ``spec`` seen by its camera.

    ``depth``: ``(h, w) float32`` planar depth in metres (0 = nothing hit; the support
    surface is hit with instance 0); ``instance``: ``(h, w) float32`` instance ids (0 =
    none), as the executor writes them into ``gt.exr``; ``amodal_depths``: target
    instance id → ``(h, w) float32`` depth of that instance alone (``{}`` when
    ``amodal`` is false). Views of one scene can share the scenes' BVHs through
    :class:`SpecRaycaster`."""
    return SpecRaycaster(spec).ground_truth(spec, amodal)
