"""Held-out real meshes for the canonical-frame tests: pybullet_data's robotics assets
(installed with the ``pybullet`` test extra) and Blender's Suzanne.

None of these were used to write the rules in :mod:`pipeline.assets.canonicalize`. The
true canonical up / forward of each was labelled by hand from depth renders of the
native files (``python tests/heldout_meshes.py OUT_DIR`` writes them), in the mesh's
*native* file axes. URDF assets (the table, the race car) are assembled from their
links' visual shapes in the URDF's rest pose through pybullet itself.
"""
from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh


def pybullet_data_path() -> Path | None:
    """``pybullet_data``'s folder, or ``None`` where pybullet is not installed."""
    try:
        import pybullet_data
    except ImportError:
        return None
    return Path(pybullet_data.getDataPath())


@dataclass(frozen=True)
class HeldOut:
    """One held-out mesh. ``up`` / ``forward``: true canonical axes as ``(3,)`` unit
    vectors in the native file axes (``forward`` ``None`` when the symmetry makes it
    moot); ``native_up``: the up axis the file was authored with (``"y"`` or ``"z"``);
    ``kind``: ``"tall"``, ``"legged"`` (legs or wheels), ``"object"`` or ``"round"``;
    ``symmetry``: the true label (canonical axes), ``None`` where it cannot be judged by
    eye (near-symmetric robots)."""

    name: str
    source: str            # path under pybullet_data, "urdf:<path>" or "suzanne"
    native_up: str
    up: tuple
    forward: tuple | None
    kind: str
    symmetry: str | None


#: Hand labels (native file axes), from the depth renders of ``write_views``.
HELDOUT: tuple[HeldOut, ...] = (
    HeldOut("duck", "duck.obj", "y", (0, 1, 0), (-1, 0, 0), "object", "none"),
    HeldOut("bunny", "bunny.obj", "z", (0, 0, 1), (0, -1, 0), "object", "none"),
    HeldOut("mug", "objects/mug.obj", "z", (0, 0, 1), (0, 1, 0), "tall", "none"),
    HeldOut("teddy", "teddy2_VHACD_CHs.obj", "y", (0, 1, 0), (0, 0, 1), "object", "none"),
    HeldOut("lego", "lego/lego.obj", "y", (0, 1, 0), None, "object", "y-quarter"),
    HeldOut("domino", "domino/domino.obj", "z", (0, 0, 1), None, "tall", "box"),
    HeldOut("torus", "torus/torus_textured.obj", "y", (0, 1, 0), None, "round", "y-cylinder"),
    HeldOut("soccerball", "soccerball.obj", "y", (0, 1, 0), None, "round", "sphere"),
    HeldOut("table", "urdf:table/table.urdf", "z", (0, 0, 1), (1, 0, 0), "legged", "y-half"),
    HeldOut("racecar", "urdf:racecar/racecar.urdf", "z", (0, 0, 1), (1, 0, 0), "legged", "none"),
    HeldOut("a1", "urdf:a1/a1.urdf", "z", (0, 0, 1), (1, 0, 0), "legged", "none"),
    HeldOut("husky", "urdf:husky/husky.urdf", "z", (0, 0, 1), None, "legged", None),
    HeldOut("r2d2", "urdf:r2d2.urdf", "z", (0, 0, 1), None, "legged", None),
    HeldOut("suzanne", "suzanne", "z", (0, 0, 1), (0, -1, 0), "object", "none"),
)


def urdf_mesh(urdf: Path) -> trimesh.Trimesh:
    """All visual shapes of a URDF in its rest pose, joined (URDF axes, metres): link
    frames from pybullet (``DIRECT``, no GUI), meshes / boxes / cylinders / spheres
    placed by their visual origins."""
    import pybullet as p

    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(urdf), physicsClientId=client, useFixedBase=True)
        parts = []
        for shape in p.getVisualShapeData(body, physicsClientId=client):
            link, geom, dims, fname, pos, orn = shape[1], shape[2], shape[3], shape[4], shape[5], shape[6]
            if link == -1:
                lpos, lorn = p.getBasePositionAndOrientation(body, physicsClientId=client)
                # visual frames are relative to the base's inertial frame
            else:
                st = p.getLinkState(body, link, physicsClientId=client)
                lpos, lorn = st[0], st[1]
            wpos, worn = p.multiplyTransforms(lpos, lorn, pos, orn)
            if geom == p.GEOM_MESH:
                m = trimesh.load(fname.decode() if isinstance(fname, bytes) else fname, force="mesh", process=False)
                m.apply_transform(np.diag([*dims[:3], 1.0]))  # URDF mesh scale
            elif geom == p.GEOM_BOX:
                m = trimesh.creation.box(extents=dims[:3])
            elif geom == p.GEOM_CYLINDER:
                m = trimesh.creation.cylinder(radius=dims[1], height=dims[0], sections=32)
            elif geom == p.GEOM_SPHERE:
                m = trimesh.creation.icosphere(subdivisions=2, radius=dims[0])
            else:
                continue
            T = np.eye(4)
            T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(worn)).reshape(3, 3)
            T[:3, 3] = wpos
            m = trimesh.Trimesh(m.vertices, m.faces, process=False)
            m.apply_transform(T)
            parts.append(m)
    finally:
        p.disconnect(client)
    return trimesh.util.concatenate(parts)


SUZANNE_SCRIPT = r"""
import sys, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_monkey_add(size=0.2)
bpy.ops.wm.obj_export(filepath=sys.argv[-2], forward_axis="Y", up_axis="Z", export_materials=False)
bpy.ops.export_scene.gltf(filepath=sys.argv[-1], export_format="GLB", export_yup=True)
"""


def suzanne_files(work: Path) -> tuple[Path, Path]:
    """Blender's Suzanne as an OBJ in Blender's own axes (z up, face towards −y) and as
    a GLB from Blender's glTF exporter (y up, face towards +z), written by a bpy
    subprocess (pymeshlab's Embree breaks ``import bpy`` in a process that loaded it)."""
    obj, glb = Path(work) / "suzanne_native.obj", Path(work) / "suzanne.glb"
    if not (obj.is_file() and glb.is_file()):
        subprocess.run([sys.executable, "-c", SUZANNE_SCRIPT, str(obj), str(glb)], check=True,
                       capture_output=True, timeout=180)
    return obj, glb


def native_mesh(item: HeldOut, work: Path) -> trimesh.Trimesh:
    """The held-out mesh in its native file axes (geometry only)."""
    root = pybullet_data_path()
    if item.source == "suzanne":
        path, _ = suzanne_files(work)
        return trimesh.load(str(path), force="mesh", process=False)
    if item.source.startswith("urdf:"):
        return urdf_mesh(root / item.source[5:])
    loaded = trimesh.load(str(root / item.source), force="mesh", process=False)
    return trimesh.Trimesh(loaded.vertices, loaded.faces, process=False)


#: Native z-up → y-up (glTF) axes: (x, y, z) → (x, z, −y), as Blender's glTF exporter.
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])


def write_views(out: Path) -> None:
    """Depth renders of every held-out mesh along ±x, ±y, ±z of its native axes (for
    labelling by eye): ``OUT/<name>.png``, six views left to right."""
    from PIL import Image

    from pipeline.core.frames import look_at_opencv
    from pipeline.geometry.raycast import render_model_depth

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for item in HELDOUT:
        mesh = native_mesh(item, out)
        c = mesh.bounds.mean(axis=0)
        r = float(np.linalg.norm(mesh.extents))
        tiles = []
        for d in np.vstack([np.eye(3), -np.eye(3)]):
            up = np.array([0, 0, 1.0]) if abs(d[2]) < 0.9 else np.array([0, 1.0, 0])
            T = look_at_opencv(c + 2.5 * r * d, c, up)
            Tinv = np.linalg.inv(T)
            K = np.array([[160.0, 0, 80], [0, 160.0, 80], [0, 0, 1]])
            depth = render_model_depth(mesh, K, Tinv[:3, :3], Tinv[:3, 3], 160, 160)
            v = depth > 0
            img = np.zeros(depth.shape, np.uint8)
            if v.any():
                lo, hi = depth[v].min(), depth[v].max()
                img[v] = (255 - 200 * (depth[v] - lo) / max(hi - lo, 1e-9)).astype(np.uint8)
            tiles.append(img)
        Image.fromarray(np.hstack(tiles)).save(out / f"{item.name}.png")


if __name__ == "__main__":
    write_views(Path(sys.argv[1]))
