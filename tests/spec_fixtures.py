"""Hand-written scene specs for the executor, job and render-command tests.

Small and fast (≤ 160x120): a box and a cylinder on a support surface, optionally a
catalog-like GLB made with trimesh, a camera with fx != fy and an off-centre principal
point.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from pipeline.core.frames import look_at_opencv, make_transform
from pipeline.core.symmetry import axis_rotation


def make_glb(path: Path) -> Path:
    """A catalog-like model.glb (canonical frame, metres): an L-shaped part made of two
    boxes as two glTF nodes with their own node transforms and a coloured material."""
    path.parent.mkdir(parents=True, exist_ok=True)
    a = trimesh.creation.box(extents=(0.08, 0.03, 0.05))
    b = trimesh.creation.box(extents=(0.03, 0.06, 0.05))
    a.visual = trimesh.visual.ColorVisuals(a, face_colors=[200, 40, 40, 255])
    b.visual = trimesh.visual.ColorVisuals(b, face_colors=[40, 40, 200, 255])
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="base", transform=make_transform(np.eye(3), [0.0, -0.015, 0.0]))
    scene.add_geometry(b, node_name="post", transform=make_transform(axis_rotation([0, 1, 0], 0.3), [0.025, 0.03, 0.0]))
    path.write_bytes(scene.export(file_type="glb"))
    return path


def make_spec(im_id: int = 0, scene_id: int = 1, width: int = 160, height: int = 120, fx: float = 190.0,
              fy: float = 175.0, cx: float | None = None, cy: float | None = None, glb: Path | None = None,
              samples: int = 2, denoiser=None, seed: int = 7, yaw: float = 0.0, passes=None) -> dict:
    """A spec dict: box (id 1, target), cylinder (id 2, target), optional GLB (id 3,
    target), a box occluder (id 4), on a wooden support; camera looking down at ~40°."""
    cx = width / 2 + 6.3 if cx is None else cx
    cy = height / 2 - 4.7 if cy is None else cy
    K = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    angle = 0.4 * im_id + yaw
    eye = np.array([0.55 * np.sin(angle), 0.42, 0.55 * np.cos(angle)])
    T_wc = look_at_opencv(eye, np.array([0.0, 0.04, 0.0]))
    Ry = lambda a: axis_rotation([0.0, 1.0, 0.0], a)
    objects = [
        {"instance_id": 1, "role": "target", "source": "primitive", "shape": "box", "size": [0.10, 0.06, 0.08],
         "T_world_object": make_transform(Ry(0.5), [-0.08, 0.03, 0.02]).tolist(),
         "material": {"kind": "principled", "params": {"base_color": [0.7, 0.5, 0.2], "roughness": 0.4}}},
        {"instance_id": 2, "role": "target", "source": "primitive", "shape": "cylinder", "size": [0.06, 0.12, 0.06],
         "T_world_object": make_transform(np.eye(3), [0.07, 0.06, -0.03]).tolist(),
         "material": {"kind": "procedural", "preset": "metal", "params": {"base_color": [0.8, 0.8, 0.85]}}},
        {"instance_id": 4, "role": "occluder", "source": "primitive", "shape": "box", "size": [0.03, 0.08, 0.03],
         "T_world_object": make_transform(Ry(0.2), [-0.065, 0.04, 0.13]).tolist(),
         "material": {"kind": "procedural", "preset": "plastic", "params": {"base_color": [0.1, 0.5, 0.2]}}},
    ]
    if glb is not None:
        objects.append({"instance_id": 3, "role": "target", "source": "catalog", "catalog_id": "lpart", "obj_id": 1,
                        "mesh_path": str(glb), "T_world_object": make_transform(Ry(-0.7), [0.0, 0.045, -0.12]).tolist(),
                        "material": {"kind": "asset"}})
    light_T = look_at_opencv(np.array([0.3, 1.0, 0.4]), np.zeros(3)) @ np.diag([1.0, -1.0, -1.0, 1.0])
    return {
        "spec_version": 1,
        "frame": {"split": "test", "scene_id": scene_id, "im_id": im_id, "tags": {}},
        "camera": {"K": K, "width": width, "height": height, "T_world_cam": T_wc.tolist(),
                   "clip_start": 0.01, "clip_end": 20.0},
        "objects": objects,
        "support": {"size": [1.2, 0.02, 1.2], "height": 0.0,
                    "material": {"kind": "procedural", "preset": "wood", "params": {}}},
        "world": {"color": [0.3, 0.3, 0.32], "strength": 0.6},
        "lights": [{"kind": "area", "T_world_light": light_T.tolist(), "power": 60.0, "color": [1.0, 0.95, 0.9],
                    "size": 0.3},
                   {"kind": "point", "T_world_light": make_transform(np.eye(3), [-0.4, 0.6, 0.3]).tolist(),
                    "power": 20.0, "size": 0.05}],
        "render": {"engine": "CYCLES", "samples": samples, "denoiser": denoiser, "seed": seed, "max_bounces": 2,
                   "exposure": 0.0},
        "passes": passes or ["rgb", "depth", "instance", "amodal"],
        "ir": None,
    }
