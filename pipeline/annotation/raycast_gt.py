"""Ground truth by Embree ray casting of the spec's meshes at pixel centres — the
executor's ``--ground-truth raycast`` path (no Cycles ground-truth renders).

Measured against the Cycles passes on the same 640x480 benchmark frames
(``bench/bench_floor.py``): depth within a micrometre (median) on pixels both give the
same id, a handful of silhouette pixels per million differing, at a tenth of the cost
on one core — and no renderer session at all, so the device that renders RGB never
touches ground truth.
"""
from __future__ import annotations

import numpy as np

from ..raycast import RaycastScene
from ..scene_spec import SceneSpec
from ..spec_geometry import object_mesh, raycast_scene_for_spec


def raycast_ground_truth(spec: SceneSpec, amodal: bool = True) -> tuple:
    """``(depth, instance, amodal_depths)`` of ``spec`` seen by its camera.

    ``depth``: ``(h, w) float32`` planar depth in metres (0 = nothing hit; the support
    surface is hit with instance 0); ``instance``: ``(h, w) float32`` instance ids (0 =
    none), as the executor writes them into ``gt.exr``; ``amodal_depths``: target
    instance id → ``(h, w) float32`` depth of that instance alone (``{}`` when
    ``amodal`` is false)."""
    cam = spec.camera
    K, T, w, h = np.asarray(cam.K, dtype=np.float64), np.asarray(cam.T_world_cam, dtype=np.float64), cam.width, cam.height
    res = raycast_scene_for_spec(spec).render(K, T, w, h)
    depth = res.depth.astype(np.float32)
    instance = np.where(depth > 0, res.instance, 0).astype(np.float32)
    alone = {}
    if amodal:
        for obj in spec.targets:
            scene = RaycastScene([object_mesh(obj)], [np.asarray(obj.T_world_object, dtype=np.float64)],
                                 [obj.instance_id])
            alone[int(obj.instance_id)] = scene.render(K, T, w, h).depth.astype(np.float32)
    return depth, instance, alone
