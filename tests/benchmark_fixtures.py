"""Catalog-like test objects and ray-cast "renders" for the planning, annotation, BOP
writer and validation tests (no Blender).

:func:`make_catalog` writes a :class:`Catalog` with a few trimesh models
(``models/<id>/model.glb`` in metres, ``model.ply`` in mm, canonical frame = box
centre); :func:`raycast_raw_frame` makes the raw frame an executor would write for a
spec, from Embree ray casts (depth, instance ids, amodal masks; a shaded RGB).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh

from pipeline.assets.catalog import Catalog, CatalogRecord
from pipeline.geometry.raycast import RaycastScene
from pipeline.geometry.spec_geometry import object_mesh, raycast_scene_for_spec
from pipeline.scene.raw_frame import RawFrame, write_raw_frame


def _l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=(0.12, 0.04, 0.07))
    a.apply_translation((0.0, -0.02, 0.0))
    b = trimesh.creation.box(extents=(0.04, 0.08, 0.07))
    b.apply_translation((0.04, 0.04, 0.0))
    return trimesh.util.concatenate([a, b])


def _mug() -> trimesh.Trimesh:
    body = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=48)
    body.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    handle = trimesh.creation.box(extents=(0.03, 0.05, 0.015))
    handle.apply_translation((0.05, 0.0, 0.0))
    return trimesh.util.concatenate([body, handle])


MODELS = {
    "lpart": (_l_shape, "none", "bracket"),
    "mug": (_mug, "none", "mug"),
    "crate": (lambda: trimesh.creation.box(extents=(0.09, 0.06, 0.05)), "box", "box"),
}


def make_catalog(root: Path, names=("lpart", "mug", "crate")) -> Catalog:
    """A catalog folder with the named models of :data:`MODELS`, obj_ids 1, 2, ..."""
    cat = Catalog(root)
    for obj_id, name in enumerate(names, start=1):
        build, sym, category = MODELS[name]
        mesh = build()
        lo, hi = mesh.bounds
        mesh.apply_translation(-(lo + hi) / 2.0)  # canonical origin = box centre
        d = cat.model_dir(name)
        d.mkdir(parents=True, exist_ok=True)
        cat.glb_path(name).write_bytes(trimesh.Scene(mesh).export(file_type="glb"))
        mm = mesh.copy()
        mm.apply_scale(1000.0)
        mm.export(cat.ply_path(name))
        verts = np.asarray(mesh.vertices)
        diam = float(np.max(np.linalg.norm(verts[:, None] - verts[None], axis=2)))
        cat.records[name] = CatalogRecord(
            id=name, obj_id=obj_id, source_path=f"/src/{name}.glb", source_sha256=f"{obj_id:064x}",
            T_canonical=np.eye(4).tolist(), size=[float(v) for v in mesh.extents], diameter=diam,
            symmetry=sym, category=category)
    cat.save()
    return cat


def raycast_raw_frame(spec, frame_dir: Path) -> RawFrame:
    """Ray-cast the spec's ground truth and write it as a raw frame (as the executor)."""
    cam = spec.camera
    K, T, w, h = np.asarray(cam.K), np.asarray(cam.T_world_cam), cam.width, cam.height
    res = raycast_scene_for_spec(spec).render(K, T, w, h, with_normals=True)
    amodal = {}
    for obj in spec.targets:
        alone = RaycastScene([object_mesh(obj)], [np.asarray(obj.T_world_object)], [obj.instance_id])
        amodal[obj.instance_id] = alone.render(K, T, w, h).depth > 0
    shade = np.clip(np.abs(res.normal_cam[..., 2]), 0, 1)
    rgb = np.zeros((h, w, 3), dtype=np.uint8)
    rgb[..., 0] = (40 + 200 * shade * (res.instance == 1)).astype(np.uint8)
    rgb[..., 1] = (40 + 150 * shade * (res.instance > 1)).astype(np.uint8)
    rgb[..., 2] = (60 + 100 * shade * (res.instance == 0) * (res.depth > 0)).astype(np.uint8)
    frame = RawFrame(rgb, res.depth.astype(np.float32), res.instance, amodal, meta={"renderer": "raycast-test"})
    write_raw_frame(frame_dir, frame, spec.to_dict())
    return frame


def small_overrides(n_views: int = 2, resolution=(128, 96), **extra) -> dict:
    """Template overrides for fast tests (few views, tiny images; the camera distance set
    by the fill alone, so the small test objects exercise near and steep views)."""
    return {"views.n_views": n_views, "camera.resolution": list(resolution), "render.samples": 1,
            "views.min_distance_m": 0.0, **extra}


def make_dataset(root: Path, names=("lpart", "mug"), n_views: int = 2, resolution=(128, 96),
                 depth_model: str = "ideal", **extra):
    """Catalog → plan → ray-cast raw frames → BOP dataset under ``root`` (sensor depth
    ``depth_model``: ideal here, so writer tests compare it with the ground truth; the
    protocol's default is the parametric D415).

    Returns ``(catalog, plan, raw_root, out_dir, report)``.
    """
    from pipeline.bop.writer import write_benchmark_dataset
    from pipeline.planning.benchmark import plan_benchmark
    from pipeline.scene.frame_key import raw_frame_dir

    cat = make_catalog(root / "catalog", names)
    plan = plan_benchmark(cat, overrides=small_overrides(n_views, resolution, **{"output.depth_model": depth_model, **extra}))
    raw_root = root / "raw"
    for spec in plan.specs:
        raycast_raw_frame(spec, raw_frame_dir(raw_root, spec))
    out = root / "dataset"
    report = write_benchmark_dataset(plan, raw_root, out)
    return cat, plan, raw_root, out, report


def stand_in_renderer(folder: Path) -> str:
    """An executable to pass as ``--blender``: the ray-casting fake worker (no bpy)."""
    exe = folder / "fake-blender"
    exe.write_text(f"#!/bin/sh\nexec {sys.executable} {Path(__file__).resolve().parent / 'fake_worker.py'} \"$@\"\n")
    exe.chmod(0o755)
    return str(exe)


def run_render_cli(argv) -> int:
    """``poseforge render ...`` through the render subcommand alone (the full CLI needs
    every other command's module); returns its exit code."""
    from pipeline.commands import render

    parser = argparse.ArgumentParser(prog="poseforge")
    render.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)
