"""BOP object models as distractors (``--distractors-from BOP_MODELS_DIR``).

Reads a BOP dataset's ``models/`` folder as the BOP toolkit writes it::

    models_info.json            # {"<obj_id>": {"diameter": mm, "min_x": mm, ...}}
    obj_000001.ply              # mm; vertex colours (LM, T-LESS...) or texture_u/texture_v
    obj_000001.png              #   + "comment TextureFile obj_000001.png" (YCB-V, HOPE...)

Each model used is converted once (:func:`ensure_distractor_glb`) to a GLB in metres,
its bounding-box centre at the origin (the catalog's canonical-frame rule), kept at its
own metric size; textures stay textures and vertex colours are baked into a texture
(:func:`pipeline.assets.texture_bake.bake_vertex_colors`), so Blender's glTF importer
shows them. A model that cannot be read is reported and skipped.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..core.errors import InputError
from ..core.io_utils import read_json, sha256_file, write_bytes, write_json
from .catalog import MODELS_INFO_FILE
from .texture_bake import bake_vertex_colors

M_PER_MM = 0.001


@dataclass(frozen=True)
class BopModelFile:
    """One model of a BOP ``models/`` folder: ``obj_id``, ``ply`` (absolute path of the
    PLY, mm) and ``diameter_m`` (models_info's ``diameter`` in metres; ``None`` when
    missing or 0)."""

    obj_id: int
    ply: str
    diameter_m: float | None = None


def scan_bop_models(models_dir: str | Path) -> tuple[list[BopModelFile], list[dict]]:
    """``(models, problems)``: the :class:`BopModelFile` s listed in ``models_info.json``
    whose PLY exists (by obj_id), and ``[{"path", "reason"}]``. Raises
    :class:`InputError` when ``models_info.json`` is missing or unreadable."""
    models_dir = Path(models_dir)
    info = read_json(models_dir / MODELS_INFO_FILE)
    if not isinstance(info, dict) or not info:
        raise InputError("models_info.json must map obj_id to model info", models_dir / MODELS_INFO_FILE)
    models: list[BopModelFile] = []
    problems: list[dict] = []
    for key in sorted(info, key=lambda k: int(k) if str(k).isdigit() else -1):
        if not str(key).isdigit():
            problems.append({"path": str(models_dir / MODELS_INFO_FILE), "reason": f"obj_id {key!r} is not a number"})
            continue
        ply = models_dir / f"obj_{int(key):06d}.ply"
        if not ply.is_file():
            problems.append({"path": str(ply), "reason": "model file listed in models_info.json not found"})
            continue
        diameter = info[key].get("diameter") if isinstance(info[key], dict) else None
        models.append(BopModelFile(obj_id=int(key), ply=str(ply.resolve()),
                                   diameter_m=float(diameter) * M_PER_MM if diameter else None))
    return models, problems


def load_bop_model(ply: str | Path) -> trimesh.Trimesh:
    """A BOP model PLY in metres, bounding-box centre at the origin, with its texture
    (UVs + image) or its vertex colours baked into a texture."""
    try:
        mesh = trimesh.load(str(ply), process=False)
    except Exception as e:
        raise InputError(f"cannot read BOP model: {e}", ply) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError("BOP model has no triangles", ply)
    mesh.apply_scale(M_PER_MM)
    lo, hi = mesh.bounds
    mesh.apply_translation(-(lo + hi) / 2.0)
    vis = mesh.visual
    if isinstance(vis, trimesh.visual.TextureVisuals) and vis.uv is not None and getattr(vis.material, "image", None) is not None:
        mat = vis.material.to_pbr() if not isinstance(vis.material, trimesh.visual.material.PBRMaterial) else vis.material
        mesh.visual = trimesh.visual.TextureVisuals(uv=vis.uv, material=mat)
        return mesh
    if not isinstance(vis, trimesh.visual.ColorVisuals):  # a texture without an image
        return mesh
    if vis.kind == "vertex":
        return bake_vertex_colors(mesh, size=512)
    if vis.kind == "face":
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=vis.vertex_colors)
        return bake_vertex_colors(mesh, size=512)
    return mesh  # no colour at all: the planner gives it a procedural material


def ensure_distractor_glb(model: BopModelFile, root: str | Path) -> Path:
    """The GLB of one scanned BOP model under ``root`` (``bop_obj_XXXXXX.glb``), written
    unless it exists for the same PLY (sha256 stamp beside it)."""
    root = Path(root)
    glb = root / f"bop_obj_{model.obj_id:06d}.glb"
    stamp_path = glb.with_suffix(".json")
    stamp = {"source": model.ply, "source_sha256": sha256_file(model.ply)}
    if glb.is_file() and stamp_path.is_file():
        try:
            if read_json(stamp_path) == stamp:
                return glb
        except InputError:
            pass
    mesh = load_bop_model(model.ply)
    write_bytes(glb, trimesh.Scene(mesh).export(file_type="glb"))
    write_json(stamp_path, stamp)
    return glb


def has_colour(mesh: trimesh.Trimesh) -> bool:
    """Whether a loaded model carries its own appearance (texture image or colours)."""
    vis = mesh.visual
    if isinstance(vis, trimesh.visual.TextureVisuals):
        return getattr(vis.material, "baseColorTexture", None) is not None or getattr(vis.material, "image", None) is not None
    return vis is not None and vis.kind is not None and not np.all(np.asarray(vis.vertex_colors)[:, :3] == np.asarray(vis.vertex_colors)[0, :3])
