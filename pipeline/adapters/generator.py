"""Generated-model mode: run an external image-to-3D command on each object's anchor
view, once, and cache its mesh normalized into the unit sphere.

The command (Hi3DGen / Trellis style, in its own environment) is called as::

    <generator-cmd> <anchor_request.json> <out_dir>

``anchor_request.json`` is the anchor view (as in the command protocol: ``rgb_path``,
``depth_path``, ``depth_scale``, ``mask_visib_path``, ``bbox_visib``, ``K``, ``obj_id``,
``scene_id``, ``im_id``); the command writes one mesh ``mesh.ply``, ``mesh.obj`` or
``mesh.glb`` into ``out_dir`` and exits 0. poseforge then centres it on its bounding-box
centre and scales it so its farthest vertex is at distance 1 (unit sphere, unitless;
its axes are the generator's own), and writes ``normalized.ply``.

Cache layout (``--generator-cache``, default ``<predictions>.generated/``)::

    <cache>/<scene:06d>_<obj:06d>/anchor_request.json
    <cache>/<scene:06d>_<obj:06d>/raw/mesh.{ply,obj,glb}     # what the command wrote
    <cache>/<scene:06d>_<obj:06d>/normalized.ply             # what the method is given
    <cache>/<scene:06d>_<obj:06d>/meta.json                  # command, anchor, centre, radius

A cached entry is reused when its ``meta.json`` names the same command and anchor. A
command that fails for one object costs that object only (its instances get no
generated model and no prediction, and the failure is reported).
"""
from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset
from ..core.errors import InputError
from ..core.io_utils import atomic_path, read_json, write_json
from ..evaluation.references import anchor_views
from .queries import anchor_request

MESH_NAMES = ("mesh.ply", "mesh.obj", "mesh.glb")


def normalize_to_unit_sphere(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """``(vertices (n, 3) centred on their box centre and scaled into the unit sphere,
    centre (3,), radius)`` with ``normalized = (v − centre) / radius``."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = (lo + hi) / 2.0
    radius = float(np.max(np.linalg.norm(v - centre, axis=1)))
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError("degenerate mesh (all vertices at one point)")
    return (v - centre) / radius, centre, radius


def _load_mesh(path: Path):
    import trimesh

    try:
        mesh = trimesh.load_mesh(path, process=False)
    except Exception as e:  # trimesh raises many kinds
        raise InputError(f"cannot read the generated mesh: {e}", path) from None
    if len(getattr(mesh, "vertices", [])) == 0 or len(getattr(mesh, "faces", [])) == 0:
        raise InputError("generated mesh has no faces", path)
    return mesh


def generate_models(ds: BopDataset, generator_cmd: str, cache_dir: str | Path, timeout_s: float = 3600.0):
    """``({(scene_id, obj_id): normalized mesh path}, failures)``: the generator run (or
    its cache reused) on every anchor of ``ds``; ``failures``: ``[{scene_id, obj_id,
    reason}]`` of objects it could not make a mesh for."""
    argv = shlex.split(generator_cmd)
    if not argv:
        raise InputError("empty --generator-cmd")
    cache_dir = Path(cache_dir)
    models, failures = {}, []
    for key, a in sorted(anchor_views(ds).items()):
        entry = cache_dir / f"{a.scene_id:06d}_{a.obj_id:06d}"
        normalized = entry / "normalized.ply"
        anchor = {"scene_id": a.scene_id, "im_id": a.im_id, "inst": a.inst}
        meta_path = entry / "meta.json"
        if meta_path.is_file() and normalized.is_file():
            try:
                meta = read_json(meta_path)
                if meta.get("command") == generator_cmd and meta.get("anchor") == anchor:
                    models[key] = normalized
                    continue
            except InputError:
                pass  # a damaged entry is made again
        try:
            models[key] = _generate_one(ds, a, argv, generator_cmd, entry, anchor, timeout_s)
        except (InputError, OSError, ValueError, subprocess.SubprocessError) as e:
            failures.append({"scene_id": a.scene_id, "obj_id": a.obj_id, "reason": str(e)})
    return models, failures


def _generate_one(ds, a, argv, generator_cmd, entry: Path, anchor: dict, timeout_s: float) -> Path:
    raw = entry / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    for name in MESH_NAMES:  # a stale mesh of an earlier command must not be taken for this one's
        (raw / name).unlink(missing_ok=True)
    req = entry / "anchor_request.json"
    write_json(req, anchor_request(ds, a))
    try:
        proc = subprocess.run([*argv, str(req), str(raw)], capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise InputError(f"generator gave no mesh within {timeout_s:.0f} s", generator_cmd) from None
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
        raise InputError(f"generator exited with code {proc.returncode}: {tail[0]}", generator_cmd)
    found = [raw / n for n in MESH_NAMES if (raw / n).is_file()]
    if not found:
        raise InputError(f"generator wrote none of {', '.join(MESH_NAMES)}", raw)
    mesh = _load_mesh(found[0])
    verts, centre, radius = normalize_to_unit_sphere(mesh.vertices)
    mesh.vertices = verts
    normalized = entry / "normalized.ply"
    with atomic_path(normalized) as tmp:
        mesh.export(tmp, file_type="ply")
    write_json(entry / "meta.json", {"command": generator_cmd, "anchor": anchor, "raw_mesh": found[0].name,
                                     "centre": centre.tolist(), "radius": radius})
    return normalized
