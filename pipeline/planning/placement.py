"""Objects resting on the floor (the plane y = 0, world y up) in stable poses, without
overlaps, as plain data — no physics engine at render time.

* :func:`stable_poses` — a model's resting poses (trimesh's quasi-static analysis of
  the convex hull, centre of mass at the mesh centroid) as y-up transforms whose lowest
  point touches y = 0, with their probabilities; deterministic (no noise sampling),
  cached per model.
* :func:`place_on_floor` — rejection sampling of positions in a disc: every item keeps
  a vertical cylinder (its footprint's bounding circle, a conservative bound) clear of
  all others, so no two objects intersect whatever their shapes.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import trimesh

from ..core.symmetry import axis_rotation

#: trimesh rests poses on z = 0 with z up; our world has y up: (x, y, z) → (x, z, -y).
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def stable_poses(mesh: trimesh.Trimesh, min_probability: float, max_poses: int = 8) -> tuple:
    """Resting poses of ``mesh`` on the floor y = 0.

    Returns ``(T (k, 4, 4), prob (k,))``: ``T`` maps the mesh frame to a world frame
    (y up) in which the mesh's lowest point is at y = 0 and its footprint centre (the
    centre of its xz bounds) at x = z = 0; ``prob`` sums to 1. Poses less likely than
    ``min_probability`` (the DR recipe's ``targets.min_pose_probability``) are dropped (at
    least the most likely one is kept; at most ``max_poses`` are).
    """
    centre = _rest_centre(mesh)
    try:
        if centre is None:  # trimesh's analysis never returns on a flat hull
            raise ValueError("flat hull")
        Ts, probs = trimesh.poses.compute_stable_poses(mesh, center_mass=centre, n_samples=1, threshold=0.0)
    except Exception:  # degenerate hulls (flat meshes): rest as modelled
        Ts, probs = np.eye(4)[None], np.ones(1)
    Ts, probs = np.asarray(Ts, dtype=np.float64).reshape(-1, 4, 4), np.asarray(probs, dtype=np.float64).reshape(-1)
    if len(probs) == 0:
        Ts, probs = np.eye(4)[None], np.ones(1)
    order = np.argsort(-probs, kind="stable")[:max_poses]
    keep = [i for i in order if probs[i] >= min_probability] or [int(order[0])]
    out = []
    for i in keep:
        T = Z_UP_TO_Y_UP @ Ts[i]
        v = trimesh.transform_points(mesh.convex_hull.vertices, T)
        lo, hi = v.min(axis=0), v.max(axis=0)
        T[:3, 3] -= np.array([(lo[0] + hi[0]) / 2.0, lo[1], (lo[2] + hi[2]) / 2.0])
        out.append(T)
    p = probs[keep]
    return np.stack(out), p / p.sum()


def _rest_centre(mesh: trimesh.Trimesh) -> np.ndarray | None:
    """Centre of mass ``(3,)`` for the resting analysis: the mesh's own when it lies
    inside the hull (an open or non-manifold mesh can put it anywhere, even at NaN, and
    the analysis then never ends), else the surface centroid; ``None`` for a flat hull."""
    from scipy.spatial import ConvexHull, QhullError

    v = np.asarray(mesh.vertices, dtype=np.float64)
    try:
        hull = ConvexHull(v)
    except (QhullError, ValueError):
        return None
    extent = float(np.ptp(v, axis=0).max())
    if not hull.volume > 1e-9 * extent ** 3:  # a sheet thinner than 1e-9 of its size
        return None
    with np.errstate(all="ignore"):
        centre = np.asarray(mesh.center_mass, dtype=np.float64)
    if np.isfinite(centre).all() and np.all(hull.equations[:, :3] @ centre + hull.equations[:, 3] <= 1e-9 * extent):
        return centre
    return np.asarray(mesh.centroid, dtype=np.float64)


_POSE_CACHE: dict = {}


def cached_stable_poses(key: str, mesh_fn, min_probability: float) -> tuple:
    """:func:`stable_poses` of the mesh ``mesh_fn()`` memoised under ``key`` (a model
    path): every scene of a run reuses one analysis per model."""
    k = (key, float(min_probability))
    if k not in _POSE_CACHE:
        _POSE_CACHE[k] = stable_poses(mesh_fn(), min_probability)
    return _POSE_CACHE[k]


@dataclass
class Footprint:
    """A resting object as the planner sees it: ``radius`` m of the bounding circle of
    its footprint about its vertical axis, ``height`` m above the floor."""

    radius: float
    height: float


def footprint(mesh: trimesh.Trimesh, T_rest: np.ndarray) -> Footprint:
    """Footprint of ``mesh`` placed by ``T_rest (4, 4)`` (footprint centre on the y axis)."""
    v = trimesh.transform_points(mesh.convex_hull.vertices, T_rest)
    return Footprint(float(np.sqrt((v[:, 0] ** 2 + v[:, 2] ** 2).max())), float(v[:, 1].max()))


class FloorPlacement(NamedTuple):
    """Result of :func:`place_on_floor`: ``xz (n, 2)`` floor positions m, ``yaw (n,)``
    rad about the vertical, ``area_radius`` m of the disc they ended up in."""

    xz: np.ndarray
    yaw: np.ndarray
    area_radius: float


def place_on_floor(footprints: Sequence[Footprint], rng: np.random.Generator, gap: float, area_radius: float,
                   max_attempts: int, grow: float = 1.1,
                   fixed: Sequence[tuple[float, float, float]] = ()) -> FloorPlacement:
    """Positions ``(n, 2)`` (x, z) m and yaws ``(n,)`` rad for ``footprints``, in order.

    Each item goes uniformly by area into the disc of radius ``area_radius``, retried up
    to ``max_attempts`` times (the DR recipe's ``placement.max_attempts``) until its circle clears every earlier one (and the
    ``fixed`` circles ``[(x, z, r)]``) by ``gap``; after each failed round the disc grows
    by ``grow``. Returns :class:`FloorPlacement` ``(xz, yaw, final_area_radius)``.
    """
    placed = [tuple(map(float, f)) for f in fixed]
    xz, yaws = [], []
    R = float(area_radius)
    for fp in footprints:
        while True:
            for _ in range(int(max_attempts)):
                rr = R * math.sqrt(float(rng.uniform()))
                a = float(rng.uniform(0.0, 2.0 * math.pi))
                x, z = rr * math.cos(a), rr * math.sin(a)
                if all(math.hypot(x - px, z - pz) >= fp.radius + pr + gap for px, pz, pr in placed):
                    break
            else:
                R *= grow
                continue
            break
        placed.append((x, z, fp.radius))
        xz.append((x, z))
        yaws.append(float(rng.uniform(0.0, 2.0 * math.pi)))
    return FloorPlacement(np.asarray(xz, dtype=np.float64).reshape(-1, 2), np.asarray(yaws), R)


def rest_transform(T_rest: np.ndarray, x: float, z: float, yaw: float) -> np.ndarray:
    """``(4, 4)`` mesh → world: the resting pose ``T_rest`` turned by ``yaw`` rad about
    the vertical (y) axis and moved to floor position ``(x, z)``."""
    R = np.eye(4)
    R[:3, :3] = axis_rotation(np.array([0.0, 1.0, 0.0]), float(yaw))
    R[0, 3], R[2, 3] = float(x), float(z)
    return R @ np.asarray(T_rest, dtype=np.float64)

