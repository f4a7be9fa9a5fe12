"""A small catalog for the DR tests: the benchmark fixtures' models, with ``crate``
re-written as a textured GLB (checkerboard on planar UVs, same vertices as its PLY) so
texture variants are exercised on an image texture and on plain colours; and the
external inputs of ``render dr`` written as their tools/datasets lay them out: texture
variants of a model (:func:`make_external_variants`), a BOP ``models/`` folder
(:func:`make_bop_models`) and CC-Textures PBR sets (:func:`make_texture_library`)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh
from asset_fixtures import similarity, textured
from benchmark_fixtures import make_catalog
from PIL import Image

from pipeline.geometry.spec_geometry import load_canonical_mesh


def make_dr_catalog(root: Path, names=("lpart", "mug", "crate")):
    cat = make_catalog(root, names)
    if "crate" in names:
        mesh = load_canonical_mesh(str(cat.glb_path("crate"))).copy()
        cat.glb_path("crate").write_bytes(trimesh.Scene(textured(mesh)).export(file_type="glb"))
    return cat


# --- external inputs of `render dr`: variants, BOP models, PBR texture sets ----------------
def _solid_image(rgb, size=16, stripes=None):
    arr = np.tile(np.asarray(rgb, dtype=np.uint8), (size, size, 1))
    if stripes is not None:
        arr[:, ::4] = stripes
    return Image.fromarray(arr, mode="RGB")


def make_external_variants(root: Path, cat, rid: str = "crate", colours=((220, 30, 30), (30, 200, 40), (40, 60, 230))):
    """``root/<rid>/`` as a texturing tool would fill it: one textured copy of the
    model per colour, each in its own frame and scale (GLB and OBJ), plus
    ``zz_wrong_shape.glb`` (the model stretched 1.6x along x) that must be rejected.
    Returns ``(accepted paths, rejected path, transforms)``."""
    folder = Path(root) / rid
    folder.mkdir(parents=True, exist_ok=True)
    base = load_canonical_mesh(str(cat.glb_path(rid)))
    paths, transforms = [], []
    for k, rgb in enumerate(colours):
        T = similarity(((1.0, 0.3 * k, -0.5), 0.4 + 0.9 * k), scale=[1.0, 2.5, 0.5][k % 3], t=(0.1 * k, 0.2, -0.3))
        m = textured(trimesh.Trimesh(base.vertices, base.faces, process=False), image=_solid_image(rgb, stripes=(250, 250, 250)))
        m.apply_transform(T)
        path = folder / (f"variant_{k:02d}.obj" if k == 1 else f"variant_{k:02d}.glb")
        if path.suffix == ".obj":
            m.export(path)
        else:
            path.write_bytes(trimesh.Scene(m).export(file_type="glb"))
        paths.append(path)
        transforms.append(T)
    wrong = textured(trimesh.Trimesh(base.vertices * np.array([1.6, 1.0, 1.0]), base.faces, process=False))
    bad = folder / "zz_wrong_shape.glb"
    bad.write_bytes(trimesh.Scene(wrong).export(file_type="glb"))
    return paths, bad, transforms


def make_bop_models(root: Path) -> Path:
    """A BOP ``models/`` folder: obj 1 a textured box (ASCII PLY with ``texture_u``/
    ``texture_v`` and ``comment TextureFile``), obj 2 a vertex-coloured cylinder (binary
    PLY), both in mm, and ``models_info.json``; obj 3 is listed but has no file."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box(extents=(60.0, 40.0, 30.0))
    import xatlas

    vmap, faces, uv = xatlas.parametrize(box.vertices.astype(np.float32), box.faces.astype(np.uint32))
    verts = box.vertices[vmap]
    _solid_image((230, 200, 20), size=32, stripes=(20, 20, 20)).save(root / "obj_000001.png")
    lines = ["ply", "format ascii 1.0", "comment TextureFile obj_000001.png", f"element vertex {len(verts)}",
             "property float x", "property float y", "property float z", "property float texture_u",
             "property float texture_v", f"element face {len(faces)}", "property list uchar int vertex_indices",
             "end_header"]
    lines += [f"{v[0]:.4f} {v[1]:.4f} {v[2]:.4f} {t[0]:.6f} {t[1]:.6f}" for v, t in zip(verts, uv, strict=True)]
    lines += [f"3 {f[0]} {f[1]} {f[2]}" for f in faces]
    (root / "obj_000001.ply").write_text("\n".join(lines) + "\n")
    cyl = trimesh.creation.cylinder(radius=25.0, height=70.0, sections=24)
    cyl.visual = trimesh.visual.ColorVisuals(cyl, vertex_colors=np.where(
        (cyl.vertices[:, 2:3] > 0), [[200, 30, 200, 255]], [[30, 200, 200, 255]]).astype(np.uint8))
    cyl.export(root / "obj_000002.ply", encoding="binary")
    info = {}
    for obj_id, m in ((1, box), (2, cyl), (3, box)):
        lo, hi = m.bounds
        info[str(obj_id)] = {"diameter": float(np.linalg.norm(hi - lo)), "min_x": float(lo[0]), "min_y": float(lo[1]),
                             "min_z": float(lo[2]), "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]),
                             "size_z": float(hi[2] - lo[2])}
    (root / "models_info.json").write_text(json.dumps(info))
    return root


def make_texture_library(root: Path, size: int = 32) -> Path:
    """CC-Textures-layout sets: ``Bricks001`` (Color, Roughness, NormalGL, Displacement,
    AmbientOcclusion; red bricks), ``Planks002`` (Color, Roughness, NormalDX only; blue
    stripes) and ``Broken003`` (no roughness: reported, not used)."""
    root = Path(root)
    yy, xx = np.mgrid[0:size, 0:size]
    flat_normal = np.zeros((size, size, 3), dtype=np.uint8)
    flat_normal[...] = (128, 128, 255)
    sets = {
        "Bricks001": {"Color": np.where(((yy // 8) % 2 == 0)[..., None], [180, 40, 30], [120, 30, 20]),
                      "Roughness": np.full((size, size, 3), 200), "NormalGL": flat_normal,
                      "Displacement": np.repeat(((xx % 8) * 30)[..., None], 3, axis=2),
                      "AmbientOcclusion": np.full((size, size, 3), 230)},
        "Planks002": {"Color": np.where(((xx // 4) % 2 == 0)[..., None], [30, 60, 200], [20, 40, 150]),
                      "Roughness": np.full((size, size, 3), 120), "NormalDX": flat_normal},
        "Broken003": {"Color": np.full((size, size, 3), 90), "NormalGL": flat_normal},
    }
    for name, maps in sets.items():
        d = root / name
        d.mkdir(parents=True, exist_ok=True)
        for key, arr in maps.items():
            ext = "jpg" if key == "Color" and name == "Planks002" else "png"
            Image.fromarray(np.asarray(arr, dtype=np.uint8), mode="RGB").save(d / f"{name}_1K_{key}.{ext}",
                                                                               quality=95)
    return root
