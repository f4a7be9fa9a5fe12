"""How clutter-like the benchmark's occluders are, and what planning them costs.

Plans the benchmark of a small catalog (the planning-test objects, or ``--catalog``)
and prints, over every occluded frame: the occluder's mode (grounded on the support /
floating) and kind (catalog object / primitive), its size relative to the target
(bounding diameters), its clearance to the target (gap between the occluder's surface
and the target's bounding sphere, in target radii), the ratio of its distance from the
camera to the target's, the share of the image it covers, and the visibility error
(|planned - target|, ray cast). Nothing is rendered.

    python bench/bench_occlusion.py [--catalog DIR] [--views 6] [--resolution 320x240]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from pipeline.geometry.raycast import RaycastScene
from pipeline.geometry.spec_geometry import object_mesh
from pipeline.planning.benchmark import plan_benchmark


def occluder_scale(occ) -> float:
    """Uniform scale carried by an occluder's pose (1 for primitives)."""
    return float(np.linalg.svd(np.asarray(occ.T_world_object)[:3, :3], compute_uv=False)[0])


def occluder_stats(plan) -> list:
    """One dict per occluded frame (see the module docstring)."""
    rows = []
    for s in plan.specs:
        if len(s.objects) < 2:
            continue
        target, occ = s.objects
        tags = s.frame["tags"]
        cams = plan.camera_plans[target.catalog_id]
        r = float(cams["radius_m"])
        c = np.asarray(target.T_world_object)[:3, 3]
        mesh = object_mesh(occ).copy()
        mesh.apply_transform(np.asarray(occ.T_world_object))
        eye = np.asarray(s.camera.T_world_cam)[:3, 3]
        _, dist, _ = trimesh.proximity.closest_point(mesh, c[None])
        lo, hi = mesh.bounds
        occ_center = (lo + hi) / 2.0
        cam = s.camera
        inst = RaycastScene([mesh], [np.eye(4)], [2]).render(np.asarray(cam.K), np.asarray(cam.T_world_cam),
                                                              cam.width, cam.height).instance
        rows.append({
            "mode": tags["occluder_mode"], "kind": "catalog" if occ.source == "catalog" else occ.shape,
            # bounding-box diagonal in the occluder's own axes (uniform scale of catalog poses)
            "size_ratio": float(np.linalg.norm(object_mesh(occ).extents) * occluder_scale(occ) / (2.0 * r)),
            "clearance_radii": float(dist[0] / r - 1.0),
            "distance_ratio": float(np.linalg.norm(occ_center - eye) / np.linalg.norm(c - eye)),
            "image_share": float((inst == 2).mean()),
            "vis_error": abs(tags["visibility_planned"] - tags["visibility_target"]),
            "material": occ.material.preset or occ.material.kind,
        })
    return rows


def summarize(rows: list) -> None:
    n = len(rows)
    print(f"occluded frames: {n}")
    for key in ("mode", "kind", "material"):
        values, counts = np.unique([r[key] for r in rows], return_counts=True)
        print(f"  {key:9s}: " + ", ".join(f"{v} {c / n:.0%}" for v, c in zip(values, counts)))
    for key in ("size_ratio", "clearance_radii", "distance_ratio", "image_share", "vis_error"):
        v = np.asarray([r[key] for r in rows])
        print(f"  {key:16s} median {np.median(v):.3f}  p10 {np.percentile(v, 10):.3f}  "
              f"p90 {np.percentile(v, 90):.3f}  max {v.max():.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--catalog", help="catalog folder (default: the planning-test objects)")
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--min-distance", type=float, default=0.5, help="views.min_distance_m (template: 0.5)")
    args = ap.parse_args()
    w, h = (int(v) for v in args.resolution.split("x"))
    if args.catalog:
        catalog = args.catalog
    else:
        from benchmark_fixtures import make_catalog

        catalog = make_catalog(Path(tempfile.mkdtemp()) / "cat")
    t0 = time.perf_counter()
    plan = plan_benchmark(catalog, overrides={"views.n_views": args.views, "camera.resolution": [w, h],
                                              "views.min_distance_m": args.min_distance, "records.split": "all"})
    dt = time.perf_counter() - t0
    print(f"planned {len(plan.specs)} frames of {len(plan.objects)} objects in {dt:.2f} s "
          f"({dt / max(1, len(plan.specs)) * 1e3:.1f} ms per frame); unreachable: {len(plan.metadata.unreachable)}")
    summarize(occluder_stats(plan))


if __name__ == "__main__":
    main()
