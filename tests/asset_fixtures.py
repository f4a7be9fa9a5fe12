"""Small mesh files built by the asset tests themselves (no downloads, deterministic)."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from pipeline.core.symmetry import axis_rotation

REPO = Path(__file__).resolve().parents[1]


def checker_image(n: int = 16, colors=((230, 40, 40), (40, 40, 230))) -> Image.Image:
    """An ``n x n`` two-colour checkerboard (RGB)."""
    ij = np.indices((n, n)).sum(axis=0) % 2
    arr = np.where(ij[..., None] == 0, np.array(colors[0]), np.array(colors[1])).astype(np.uint8)
    return Image.fromarray(arr)


def textured(mesh: trimesh.Trimesh, image=None, seed: int = 0) -> trimesh.Trimesh:
    """``mesh`` with planar UVs from x/y and an image texture."""
    v = mesh.vertices
    uv = (v[:, :2] - v[:, :2].min(0)) / np.maximum(np.ptp(v[:, :2], axis=0), 1e-9)
    mesh = mesh.copy()
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=image if image is not None else checker_image())
    return mesh


def similarity(angle_axis=((1.0, 2.0, 3.0), 0.7), scale: float = 1.0, t=(0.3, -0.2, 0.5)) -> np.ndarray:
    """A ``(4, 4)`` similarity ``[s R | t]``."""
    T = np.eye(4)
    T[:3, :3] = scale * axis_rotation(np.asarray(angle_axis[0]), angle_axis[1])
    T[:3, 3] = t
    return T


def l_shape(long=0.20, short=0.08, thick=0.03) -> trimesh.Trimesh:
    """An asymmetric L (drill-like) solid, metres, box-centred roughly at the origin."""
    a = trimesh.creation.box((long, thick, thick))
    b = trimesh.creation.box((thick, short, thick))
    b.apply_translation((long / 2 - thick / 2, -short / 2 - thick / 2, 0))
    return trimesh.util.concatenate([a, b])


def two_part_scene() -> tuple[trimesh.Scene, list[np.ndarray]]:
    """A textured box and a red-material cylinder with node transforms (a parent node
    with a child); returns the scene and each part's world vertices."""
    box = textured(trimesh.creation.box((0.12, 0.04, 0.06)))
    cyl = trimesh.creation.cylinder(radius=0.015, height=0.05, sections=24)
    cyl.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(baseColorFactor=[200, 20, 20, 255]))
    scene = trimesh.Scene()
    T_box = similarity(((0, 1, 0), 0.4), 1.0, (0.1, 0.0, 0.0))
    scene.add_geometry(box, node_name="body", geom_name="body", transform=T_box)
    T_cyl_local = np.eye(4)
    T_cyl_local[:3, 3] = (0.0, 0.05, 0.0)
    scene.add_geometry(cyl, node_name="knob", geom_name="knob", parent_node_name="body", transform=T_cyl_local)
    world = [trimesh.transform_points(box.vertices, T_box), trimesh.transform_points(cyl.vertices, T_box @ T_cyl_local)]
    return scene, world


def write_obj(path: Path, vertices, faces, mtl: str | None = None) -> Path:
    """A plain-text OBJ (1-based faces); ``mtl``: MTL text written beside it."""
    lines = []
    if mtl is not None:
        (path.parent / (path.stem + ".mtl")).write_text(mtl)
        lines += [f"mtllib {path.stem}.mtl", "usemtl m"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, dtype=float)]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def glb_bytes(mesh_or_scene) -> bytes:
    scene = mesh_or_scene if isinstance(mesh_or_scene, trimesh.Scene) else trimesh.Scene(mesh_or_scene)
    return scene.export(file_type="glb")


BLENDER_FIXTURES = textwrap.dedent(
    """
    import sys, bpy
    out = sys.argv[1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(0.1, 0.0, 0.0))
    cube = bpy.context.active_object
    bpy.ops.object.armature_add(location=(0.0, 0.0, 0.0))
    arm = bpy.context.active_object
    cube.parent = arm
    mod = cube.modifiers.new("arm", "ARMATURE"); mod.object = arm
    arm.keyframe_insert("location", frame=1); arm.location = (1.0, 0.0, 0.0); arm.keyframe_insert("location", frame=20)
    bpy.context.scene.frame_set(1)
    bpy.ops.export_scene.fbx(filepath=out + "/rigged.fbx")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.05, location=(0.0, 0.0, 0.3), segments=16, ring_count=8)
    bpy.ops.mesh.primitive_cube_add(size=0.1, location=(0.0, 0.0, 0.0))
    bpy.ops.export_scene.gltf(filepath=out + "/draco.glb", export_format="GLB", export_draco_mesh_compression_enable=True)
    print("fixtures ok")
    """
)


def make_blender_fixtures(out_dir: Path) -> dict:
    """``rigged.fbx`` (0.2 m cube at x=0.1 m parented to an animated armature) and
    ``draco.glb`` (Draco-compressed 0.1 m cube + r=0.05 m sphere 0.3 m above it, Blender
    z up), written by the bpy wheel in a subprocess."""
    out_dir.mkdir(parents=True, exist_ok=True)
    script = out_dir / "make_fixtures.py"
    script.write_text(BLENDER_FIXTURES)
    proc = subprocess.run([sys.executable, str(script), str(out_dir)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "fixtures ok" in proc.stdout, proc.stderr[-2000:]
    return {"fbx": out_dir / "rigged.fbx", "draco": out_dir / "draco.glb"}
