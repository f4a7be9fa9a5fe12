"""Benchmark of the evaluation metrics (prints figures; no assertions).

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_metrics.py [--quick]

* exact 3D IoU: box pairs per second on one core (random overlapping pairs);
* VSD: ms per pose at 640x480 with a ~10k-face model (two Embree renders + masks);
* MSSD / MSPD / ADD-S: poses per second with 1,000 model points (no symmetry, a
  discrete z-180° symmetry, and a continuous one: 315 transforms).
Targets (issue 4): >= 100,000 pairs/s, <= 20 ms, >= 1,000 poses/s.

Times are CPU seconds of this process (``time.process_time``) with one thread, so the
figures stay meaningful on a machine shared with other jobs; wall-clock is printed too.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the targets state
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from pipeline.core.symmetry import axis_rotation
from pipeline.metrics import (
    ModelRenderer,
    adds_batch,
    iou_3d_batch,
    iou_3d_symmetric_batch,
    mspd_batch,
    mssd_batch,
    symmetry_transforms,
    vsd,
)

WALL: list = []


def _best_of(fn, repeats: int) -> float:
    """Best CPU time of ``repeats`` runs (the wall time of that run goes to ``WALL``)."""
    best, best_wall = np.inf, np.inf
    for _ in range(repeats):
        t0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu, wall = time.process_time() - t0, time.perf_counter() - w0
        if cpu < best:
            best, best_wall = cpu, wall
    WALL.append(best_wall)
    return best


def bench_iou(n: int, repeats: int) -> None:
    rng = np.random.default_rng(0)
    sa, sb = rng.uniform(0.5, 2.0, (n, 3)), rng.uniform(0.5, 2.0, (n, 3))
    Ta = np.tile(np.eye(4), (n, 1, 1))
    Tb = Ta.copy()
    Ta[:, :3, :3] = Rotation.random(n, random_state=1).as_matrix()
    Tb[:, :3, :3] = Rotation.random(n, random_state=2).as_matrix()
    Ta[:, :3, 3] = rng.uniform(-0.5, 0.5, (n, 3))
    Tb[:, :3, 3] = rng.uniform(-0.5, 0.5, (n, 3))
    iou = iou_3d_batch(sa, Ta, sb, Tb)
    dt = _best_of(lambda: iou_3d_batch(sa, Ta, sb, Tb), repeats)
    print(f"3D IoU (exact)      {n / dt:12,.0f} pairs/s   ({n} random pairs, {np.mean(iou > 0):.0%} overlapping, best of {repeats};"
          f" wall {n / WALL[-1]:,.0f})")
    m = max(1, n // 50)
    dt = _best_of(lambda: iou_3d_symmetric_batch(sa[:m], Ta[:m], sb[:m], Tb[:m], "y-quarter"), 1)
    print(f"3D IoU y-quarter    {m / dt:12,.0f} pairs/s   (max over the group: 2 evaluations)")
    dt = _best_of(lambda: iou_3d_symmetric_batch(sa[:m], Ta[:m], sb[:m], Tb[:m], "y-cone"), 1)
    print(f"3D IoU y-cone       {m / dt:12,.0f} pairs/s   (continuous: 94 evaluations per pair)")


def bench_vsd(n_poses: int) -> None:
    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[50, 50])  # 9,600 faces
    mesh = trimesh.Trimesh(mesh.vertices * [80.0, 50.0, 40.0], mesh.faces)  # an ellipsoid, mm
    K = np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])
    W, H = 640, 480
    R_g, t_g = Rotation.random(random_state=3).as_matrix(), np.array([20.0, -10.0, 700.0])
    rend = ModelRenderer(mesh)
    depth = rend.depth(K, R_g, t_g, W, H)
    diam = float(np.linalg.norm(mesh.extents))
    rng = np.random.default_rng(1)
    poses = [(Rotation.random(random_state=10 + i).as_matrix(), t_g + rng.normal(size=3) * 10) for i in range(n_poses)]
    vsd(*poses[0], R_g, t_g, depth, K, rend, diameter=diam)  # warm-up (BVH built in the constructor)
    def run():
        for R, t in poses:
            vsd(R, t, R_g, t_g, depth, K, rend, diameter=diam)

    dt = _best_of(run, 1) / n_poses
    x0, y0, x1, y1 = rend.roi(K, R_g, t_g, W, H)
    print(f"VSD                 {dt * 1e3:12.1f} ms/pose  (640x480, {len(mesh.faces):,} faces, object box {x1 - x0}x{y1 - y0} px,"
          f" 2 renders per pose)")


def bench_point_errors(n_poses: int, repeats: int) -> None:
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(1000, 3)) * [60.0, 40.0, 25.0]
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    R_e = Rotation.random(n_poses, random_state=4).as_matrix()
    R_g = Rotation.random(n_poses, random_state=5).as_matrix()
    t_g = np.tile([0.0, 0.0, 800.0], (n_poses, 1))
    t_e = t_g + rng.normal(size=(n_poses, 3)) * 10
    # realistic estimates: near the GT (within ~20°), as after any decent pose method
    R_near = np.array([R_g[i] @ axis_rotation(rng.normal(size=3), np.radians(rng.uniform(0, 20))) for i in range(n_poses)])
    flip = np.eye(4)
    flip[:3, :3] = axis_rotation("z", np.pi)
    sym_sets = {
        "none": None,
        "z-180 (2)": symmetry_transforms({"symmetries_discrete": [flip.reshape(-1).tolist()]}),
        "z-cont. (315)": symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}),
    }
    dt = _best_of(lambda: adds_batch(R_e, t_e, R_g, t_g, pts), repeats)
    print(f"ADD-S (KD-tree)     {n_poses / dt:12,.0f} poses/s  (1,000 points)")
    for name, syms in sym_sets.items():
        for label, Re in (("random R", R_e), ("near GT", R_near)):
            d1 = _best_of(lambda: mssd_batch(Re, t_e, R_g, t_g, pts, syms), repeats)
            d2 = _best_of(lambda: mspd_batch(Re, t_e, R_g, t_g, K, pts, syms), repeats)
            print(f"MSSD / MSPD         {n_poses / d1:9,.0f} / {n_poses / d2:,.0f} poses/s  (1,000 points, symmetry {name}, {label})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="smaller sizes (smoke run)")
    args = ap.parse_args()
    q = args.quick
    bench_iou(20_000 if q else 100_000, 1 if q else 3)
    bench_vsd(5 if q else 30)
    bench_point_errors(200 if q else 1000, 1 if q else 3)


if __name__ == "__main__":
    main()
