"""The 2048-point complete shape of a model (canonical frame, metres).

Points are sampled uniformly by area on the surface (``oversample × n`` of them, from a
fixed seed), then thinned to ``n`` by farthest-point sampling starting at the first
sample: even coverage, deterministic for a given mesh. :func:`cached_shape_points`
stores the result as a ``(n, 3) float32`` ``.npy`` once per model.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from ..core.io_utils import atomic_path
from ..core.sampling import farthest_point_indices as farthest_point_sampling

N_SHAPE_POINTS = 2048


def sample_shape_points(mesh: trimesh.Trimesh, n: int = N_SHAPE_POINTS, oversample: int = 8, seed: int = 0) -> np.ndarray:
    """``(n, 3) float32`` points on ``mesh`` (its frame and units): area-uniform
    samples thinned by farthest-point sampling."""
    rng = np.random.default_rng(seed)
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    m = int(n) * int(oversample)
    face = rng.choice(len(tri), size=m, p=area / area.sum())
    # Uniform barycentric coordinates (reflect the unit square onto the triangle).
    u, v = rng.uniform(size=m), rng.uniform(size=m)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[face]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return pts[farthest_point_sampling(pts, n)].astype(np.float32)


def cached_shape_points(mesh_loader, path: str | Path, n: int = N_SHAPE_POINTS, source_key: str | None = None) -> np.ndarray:
    """Shape points from ``path`` when it holds a ``(n, 3) float32`` array made from the
    same source (``source_key``, e.g. the model file's sha256, kept in ``<path>.source``),
    else computed with ``mesh_loader()`` (a callable returning the canonical mesh) and
    written atomically to ``path`` — so a model edited since (``poseforge annotate``) gets
    new points."""
    path = Path(path)
    key_path = path.with_name(path.name + ".source")
    if path.is_file():
        try:
            arr = np.load(path)
            same_source = source_key is None or (key_path.is_file() and key_path.read_text().strip() == source_key)
            if arr.shape == (n, 3) and arr.dtype == np.float32 and same_source:
                return arr
        except (OSError, ValueError):
            pass  # a damaged cache is recomputed
    pts = sample_shape_points(mesh_loader(), n)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, pts)
    if source_key is not None:
        with atomic_path(key_path) as tmp:
            tmp.write_text(source_key + "\n")
    return pts
