"""Sample inputs for ``render dr``'s external sources, made by code (``make demo``; no
download): a CC-Textures-layout PBR folder, a BOP ``models/`` folder of real meshes
from ``pybullet_data`` (when installed), and external texture variants of a catalog
model as a texturing tool would deliver them (own frame and scale, one of the wrong
shape, which ``render dr`` must reject).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from ..core.errors import InputError
from ..core.io_utils import write_bytes
from .loading import concatenate_meshes
from .texture_bake import bake_pattern, draw_pattern_params, value_noise

#: pybullet_data meshes used as BOP models: (file, longest side m)
PYBULLET_MODELS = (("duck.obj", 0.09), ("lego/lego.obj", 0.07), ("objects/mug.obj", 0.11), ("bunny.obj", 0.10))


def _save(img: np.ndarray, path: Path) -> None:
    Image.fromarray(np.clip(np.rint(img * 255), 0, 255).astype(np.uint8), mode="RGB").save(path)


def write_texture_library(root: str | Path, size: int = 256, seed: int = 0) -> Path:
    """Four PBR sets in the ambientCG layout (``<Name>/<Name>_1K_{Color,Roughness,
    NormalGL,Displacement,AmbientOcclusion}.png``): bricks, planks, tiles, concrete,
    each from a height field (normal map by finite differences, OpenGL +y)."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] / float(size)
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    noise = value_noise(pts, int(rng.integers(2**31)), 16.0, 4).reshape(size, size)
    sets = {}
    row = np.floor(yy * 8)
    brick = ((np.abs(((xx * 4 + 0.5 * (row % 2)) % 1.0) - 0.5) < 0.47) & (np.abs((yy * 8) % 1.0 - 0.5) < 0.42))
    sets["Bricks031"] = (brick * (0.8 + 0.2 * noise), np.where(brick[..., None], [0.55, 0.2, 0.12], [0.7, 0.68, 0.62]))
    plank = np.floor(xx * 5)
    grain = value_noise(np.column_stack([xx.ravel() * 40, yy.ravel() * 2, plank.ravel()]), 7, 1.0, 3).reshape(size, size)
    gap = (np.abs((xx * 5) % 1.0 - 0.5) < 0.48).astype(float)
    sets["WoodFloor041"] = (gap * (0.6 + 0.4 * grain), (0.35 + 0.3 * grain)[..., None] * np.array([1.0, 0.7, 0.45]))
    tile = (np.abs((xx * 6) % 1.0 - 0.5) < 0.46) & (np.abs((yy * 6) % 1.0 - 0.5) < 0.46)
    sets["Tiles074"] = (tile.astype(float), np.where(tile[..., None], [0.85, 0.88, 0.9], [0.3, 0.3, 0.32]))
    sets["Concrete034"] = (noise, (0.45 + 0.25 * noise)[..., None] * np.ones(3))
    for name, (height, colour) in sets.items():
        d = root / name
        d.mkdir(parents=True, exist_ok=True)
        gy, gx = np.gradient(height.astype(np.float64) * 4.0)
        n = np.dstack([-gx, gy, np.ones_like(gx)])  # +y up in the image: OpenGL convention
        n /= np.linalg.norm(n, axis=2, keepdims=True)
        _save(np.asarray(colour) * (0.85 + 0.15 * noise[..., None]), d / f"{name}_1K_Color.png")
        _save(np.repeat((0.45 + 0.5 * (1 - height))[..., None], 3, axis=2), d / f"{name}_1K_Roughness.png")
        _save(n * 0.5 + 0.5, d / f"{name}_1K_NormalGL.png")
        _save(np.repeat(height[..., None], 3, axis=2), d / f"{name}_1K_Displacement.png")
        _save(np.repeat((0.7 + 0.3 * height)[..., None], 3, axis=2), d / f"{name}_1K_AmbientOcclusion.png")
    return root


def write_bop_models(root: str | Path) -> Path:
    """A BOP ``models/`` folder (PLY in mm with vertex colours, ``models_info.json``) of
    real meshes from ``pybullet_data`` scaled to household sizes. Raises
    :class:`InputError` when ``pybullet_data`` is not installed."""
    try:
        import pybullet_data
    except ImportError:
        raise InputError("pybullet_data is not installed (pip install pybullet)") from None
    src, root = Path(pybullet_data.getDataPath()), Path(root)
    root.mkdir(parents=True, exist_ok=True)
    info = {}
    for obj_id, (name, longest) in enumerate(PYBULLET_MODELS, start=1):
        mesh = trimesh.load_mesh(str(src / name), process=False)
        if isinstance(mesh.visual, trimesh.visual.TextureVisuals) and mesh.visual.uv is not None:
            mesh.visual = mesh.visual.to_color()
        else:  # plain meshes get a colour of their own
            c = np.array([[200, 60, 40, 255], [40, 120, 200, 255], [90, 170, 60, 255], [220, 200, 60, 255]])[obj_id % 4]
            mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile(c, (len(mesh.vertices), 1)))
        mesh.apply_scale(1000.0 * longest / float(mesh.extents.max()))  # mm
        lo, hi = mesh.bounds
        mesh.apply_translation(-(lo + hi) / 2.0)
        write_bytes(root / f"obj_{obj_id:06d}.ply", trimesh.exchange.ply.export_ply(mesh, encoding="binary"))
        lo, hi = mesh.bounds
        v = np.asarray(mesh.convex_hull.vertices)
        diameter = float(np.max(np.linalg.norm(v[:, None] - v[None], axis=2)))
        info[str(obj_id)] = {"diameter": diameter, "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
                             "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]), "size_z": float(hi[2] - lo[2])}
    write_bytes(root / "models_info.json", json.dumps(info, indent=1).encode())
    return root


def write_variant_samples(model_glb: str | Path, folder: str | Path, diameter: float, n: int = 3, seed: int = 0,
                          wrong_shape: bool = True) -> list:
    """``n`` re-textured copies of a model (baked procedural textures), each moved by a
    random similarity, as GLBs in ``folder`` — what a texturing tool returns — plus
    ``zz_wrong_shape.glb`` (stretched 1.5x: must be rejected). Returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scene = trimesh.load_scene(str(model_glb), process=False)
    base = concatenate_meshes([trimesh.Trimesh(g.vertices, g.faces, process=False) for g in scene.dump()
                                if isinstance(g, trimesh.Trimesh)])
    rng = np.random.default_rng(seed)
    paths = []
    for k in range(int(n)):
        m = bake_pattern(base, draw_pattern_params(rng, diameter), size=256)
        T = trimesh.transformations.random_rotation_matrix(rng.uniform(size=3))
        T[:3, :3] *= float(rng.uniform(0.5, 2.0))
        T[:3, 3] = rng.uniform(-0.5, 0.5, size=3)
        m.apply_transform(T)
        path = folder / f"variant_{k:03d}.glb"
        write_bytes(path, trimesh.Scene(m).export(file_type="glb"))
        paths.append(path)
    if wrong_shape:
        m = base.copy()
        m.apply_scale([1.5, 1.0, 1.0])
        path = folder / "zz_wrong_shape.glb"
        write_bytes(path, trimesh.Scene(m).export(file_type="glb"))
        paths.append(path)
    return paths
