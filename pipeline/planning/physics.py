"""Physics placement (``placement.mode: physics``): objects dropped onto the floor with
Blender's rigid-body simulation, settled poses recorded in the scene specs, then
checked here with meshes.

* :func:`collision_parts` — convex pieces of a model (its connected components'
  hulls, a convex decomposition for models built of convex parts; one hull otherwise).
* :func:`drop_poses` — start poses: random orientations, bounding spheres stacked
  without overlap over a disc (plain Python, seeded).
* :func:`settle` — runs the ``physics`` batch job (:mod:`blender_addon.physics`) in a
  Blender subprocess for many scenes at once; results are cached by the request's
  hash, so re-planning (resume) never re-simulates and always gets the same poses.
* :func:`check_settled` — every object resting (lowest point within ``rest_tol_m`` of
  the floor, or its surface within ``rest_tol_m`` of another object), none below the
  floor, and no two interpenetrating by more than ``penetration_tol_m`` (surface
  samples of one inside a watertight component of the other, depth = distance to that
  component's surface; Embree inside tests).
"""
from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from ..errors import PoseforgeError
from ..io_utils import read_json, write_json
from ..jobs.worker_process import BATCH_SCRIPT, worker_env

REST_TOL_M = 0.002
PENETRATION_TOL_M = 0.001
MAX_PARTS = 16


#: Meshes with more faces are not split into parts (one hull; splitting is slow).
MAX_SPLIT_FACES = 50000
_PARTS_CACHE: dict = {}


def mesh_components(mesh: trimesh.Trimesh) -> list:
    """Connected components of a mesh (memoised per mesh object; one piece when it has
    more than :data:`MAX_SPLIT_FACES` faces)."""
    key = id(mesh)
    hit = _PARTS_CACHE.get(key)
    if hit is None or hit[0] is not mesh:
        parts = mesh.split(only_watertight=False) if len(mesh.faces) <= MAX_SPLIT_FACES else []
        hit = (mesh, list(parts) if len(parts) else [mesh])
        if len(_PARTS_CACHE) > 512:  # bounded: primitives are new meshes in every scene
            _PARTS_CACHE.clear()
        _PARTS_CACHE[key] = hit
    return hit[1]


def collision_parts(mesh: trimesh.Trimesh, max_parts: int = MAX_PARTS) -> list:
    """Convex pieces ``[(k, 3) hull vertices]`` (mesh frame, m) for the simulation."""
    parts = mesh_components(mesh)
    if 1 < len(parts) <= max_parts:
        return [np.asarray(p.convex_hull.vertices, dtype=np.float64) for p in parts]
    return [np.asarray(mesh.convex_hull.vertices, dtype=np.float64)]


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return trimesh.transformations.quaternion_matrix(q)


def drop_poses(meshes: list, rng: np.random.Generator, radius_m: float, fixed_orientation: list | None = None,
               gap_m: float = 0.005) -> list:
    """Start poses ``[(4, 4)]`` mesh → world (y up) above the floor: each object turned
    at random (or by ``fixed_orientation[i]`` when not None), its bounding sphere centred
    over a uniform point of the disc ``radius_m`` and as low as it goes without meeting
    the floor or an earlier sphere (plus ``gap_m``)."""
    placed: list[tuple[float, float, float, float]] = []  # bounding spheres: x, y, z, r
    out: list[np.ndarray] = []
    for i, m in enumerate(meshes):
        T = _random_rotation(rng) if not fixed_orientation or fixed_orientation[i] is None else np.array(
            fixed_orientation[i], dtype=np.float64)
        c_local = np.asarray(m.bounding_sphere.primitive.center if len(m.vertices) > 3 else m.vertices.mean(0))
        r = float(np.linalg.norm(np.asarray(m.vertices) - c_local, axis=1).max())
        rr, a = radius_m * math.sqrt(float(rng.uniform())), float(rng.uniform(0.0, 2.0 * math.pi))
        x, z = rr * math.cos(a), rr * math.sin(a)
        y = r + gap_m
        for px, py, pz, pr in placed:
            dh = math.hypot(x - px, z - pz)
            if dh < r + pr + gap_m:
                y = max(y, py + math.sqrt((r + pr + gap_m) ** 2 - dh ** 2))
        placed.append((x, y, z, r))
        centre_world = T[:3, :3] @ c_local
        T = T.copy()
        T[:3, 3] = np.array([x, y, z]) - centre_world
        out.append(T)
    return out


def _request_digest(scene_req: dict, settings: dict) -> str:
    blob = json.dumps({"scene": scene_req, "settings": settings}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:32]


@dataclass(frozen=True)
class SettleResult:
    """One simulated scene of :func:`settle`: ``key`` the request's; ``T`` instance id
    (str) → settled ``(4, 4)`` mesh → world (y up, m, nested lists); ``speed_m_s``
    instance id → speed when the simulation stopped; ``seconds`` its wall time (``None``
    when the job did not say)."""

    key: str
    T: dict[str, list]
    speed_m_s: dict[str, float]
    seconds: float | None

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SettleResult:
        """From the physics job's JSON (:mod:`blender_addon.physics`; extra keys ignored)."""
        return cls(data.get("key", ""), data["T"], data.get("speed_m_s", {}), data.get("seconds"))


def settle(scene_requests: list, cache_dir: str | Path, settings: dict | None = None, blender: str | None = None,
           timeout_s: float = 1800.0) -> list[SettleResult]:
    """Settled poses of each scene request (``{"key", "floor_half_m", "objects": [{"id",
    "T_start", "parts", "mass_kg"}]}``, see :mod:`blender_addon.physics`): results in
    request order. Uncached scenes are simulated in one Blender subprocess (the bpy
    module of this Python, or ``blender`` binary; its JSON results are the cache
    entries); raises :class:`PoseforgeError` when it fails."""
    settings = dict(settings or {})
    cache_dir = Path(cache_dir)
    digests = [_request_digest(r, settings) for r in scene_requests]
    results, todo = {}, []
    for d, r in zip(digests, scene_requests, strict=True):
        path = cache_dir / f"{d}.json"
        if path.is_file():
            try:
                results[d] = read_json(path)
                continue
            except Exception:
                pass  # a damaged cache entry is simulated again
        todo.append((d, r))
    if todo:
        with tempfile.TemporaryDirectory(prefix="pf_physics_") as tmp:
            req, res = Path(tmp) / "request.json", Path(tmp) / "result.json"
            req.write_text(json.dumps({"settings": settings, "scenes": [r for _, r in todo]}))
            cmd = ([str(blender), "-b", "--factory-startup", "-P", str(BATCH_SCRIPT), "--"] if blender
                   else [sys.executable, str(BATCH_SCRIPT)]) + ["physics", str(req), str(res)]
            proc = subprocess.run(cmd, env=worker_env(blender), capture_output=True, text=True, timeout=timeout_s)
            if proc.returncode != 0 or not res.is_file():
                tail = (proc.stderr or "").strip().splitlines()[-3:]
                raise PoseforgeError(f"physics job failed (exit {proc.returncode}): {' | '.join(tail)}")
            out = json.loads(res.read_text())["scenes"]
        for (d, _), r in zip(todo, out, strict=True):
            write_json(cache_dir / f"{d}.json", r)
            results[d] = r
    return [SettleResult.from_dict(results[d]) for d in digests]


def _components(mesh: trimesh.Trimesh) -> list:
    """Watertight components (inside tests need closed surfaces)."""
    return [p for p in mesh_components(mesh) if p.is_watertight] or ([mesh] if mesh.is_watertight else [])


def _surface_points(mesh: trimesh.Trimesh, n: int, seed: int = 0) -> np.ndarray:
    pts, _ = trimesh.sample.sample_surface(mesh, int(n), seed=int(seed))
    return np.concatenate([np.asarray(mesh.vertices), np.asarray(pts)])


def penetration_depth(mesh_a, T_a, mesh_b, T_b, n_samples: int = 600) -> float:
    """Depth (m) to which ``mesh_a`` at ``T_a`` enters ``mesh_b`` at ``T_b``: the largest
    distance from a surface sample of A inside a watertight component of B to that
    component's surface (0 when none is inside)."""
    pts_w = trimesh.transform_points(_surface_points(mesh_a, n_samples), T_a)
    pts_b = trimesh.transform_points(pts_w, np.linalg.inv(T_b))
    depth = 0.0
    for comp in _components(mesh_b):
        lo, hi = comp.bounds
        near = np.all((pts_b >= lo) & (pts_b <= hi), axis=1)
        if not near.any():
            continue
        cand = pts_b[near]
        inside = comp.contains(cand)
        if inside.any():
            _, d, _ = trimesh.proximity.closest_point(comp, cand[inside])
            depth = max(depth, float(d.max()))
    return depth


def surface_gap(mesh_a, T_a, mesh_b, T_b, n_samples: int = 600, near_m: float = REST_TOL_M) -> float:
    """Smallest distance (m) from a surface sample of A to B's surface — exact for gaps
    up to about ``near_m`` (a k-d tree on B's samples picks the candidates the exact
    point-to-triangle query then measures; farther gaps are k-d tree upper bounds)."""
    from scipy.spatial import cKDTree

    pts_b = trimesh.transform_points(trimesh.transform_points(_surface_points(mesh_a, n_samples), T_a),
                                     np.linalg.inv(T_b))
    dense = _surface_points(mesh_b, 4 * n_samples, seed=1)
    spacing = 2.0 * math.sqrt(float(mesh_b.area) / len(dense))
    d_kd, _ = cKDTree(dense).query(pts_b)
    cand = d_kd < near_m + spacing
    if not cand.any():
        return float(d_kd.min())
    _, d, _ = trimesh.proximity.closest_point(mesh_b, pts_b[cand])
    return float(d.min())


@dataclass(frozen=True)
class RestingObject:
    """How object ``index`` of a settled layout rests: ``lowest_m`` its lowest point above
    the floor (m, negative: below it); ``on`` ``"floor"``, the index of the object it
    rests on, or ``None`` (not resting)."""

    index: int
    lowest_m: float
    on: str | int | None


@dataclass(frozen=True)
class Penetration:
    """Objects ``a`` and ``b`` of a layout interpenetrate ``depth_m`` metres."""

    a: int
    b: int
    depth_m: float


@dataclass(frozen=True)
class SettleCheck:
    """Result of :func:`check_settled`: ``ok`` when every object rests and nothing
    interpenetrates; ``objects`` one :class:`RestingObject` per object, in order;
    ``penetrations`` the pairs deeper than the tolerance; ``max_penetration_m`` the
    deepest of all pairs (m)."""

    ok: bool
    objects: list[RestingObject]
    penetrations: list[Penetration]
    max_penetration_m: float

    @property
    def not_resting(self) -> list[int]:
        """Indices of the objects that rest on nothing."""
        return [o.index for o in self.objects if o.on is None]

    @property
    def stacked(self) -> int:
        """How many objects rest on another object."""
        return sum(1 for o in self.objects if o.on not in (None, "floor"))

    def to_dict(self) -> dict[str, Any]:
        """``{"ok", "objects": [{"index", "lowest_m", "on"}], "penetrations": [{"a", "b",
        "depth_m"}], "max_penetration_m"}``."""
        return asdict(self)


def check_settled(meshes: list, transforms: list, floor_y: float = 0.0, rest_tol_m: float = REST_TOL_M,
                  penetration_tol_m: float = PENETRATION_TOL_M) -> SettleCheck:
    """Mesh test of a settled layout (``meshes[i]`` at ``transforms[i] (4, 4)``, world y up):
    every object rests (on the floor, lowest point within ``rest_tol_m``, or touching an
    object below it) and no pair interpenetrates deeper than ``penetration_tol_m`` (m)."""
    world = [trimesh.transform_points(np.asarray(m.vertices), np.asarray(T)) for m, T in zip(meshes, transforms, strict=True)]
    boxes = [(w.min(axis=0), w.max(axis=0)) for w in world]
    objects: list[RestingObject] = []
    penetrations: list[Penetration] = []
    max_pen = 0.0
    n = len(meshes)
    touching = [[False] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            (lo_i, hi_i), (lo_j, hi_j) = boxes[i], boxes[j]
            if np.any(lo_i > hi_j + rest_tol_m) or np.any(lo_j > hi_i + rest_tol_m):
                continue
            d = max(penetration_depth(meshes[i], transforms[i], meshes[j], transforms[j]),
                    penetration_depth(meshes[j], transforms[j], meshes[i], transforms[i]))
            max_pen = max(max_pen, d)
            if d > penetration_tol_m:
                penetrations.append(Penetration(i, j, d))
            if d > 0 or surface_gap(meshes[i], transforms[i], meshes[j], transforms[j], near_m=rest_tol_m) <= rest_tol_m:
                touching[i][j] = touching[j][i] = True
    for i in range(n):
        lowest = float(world[i][:, 1].min() - floor_y)
        on: str | int | None = None
        if -penetration_tol_m <= lowest <= rest_tol_m:
            on = "floor"
        else:
            # resting on something: touching an object whose top is below this one's top
            below = [j for j in range(n) if touching[i][j] and boxes[j][0][1] < boxes[i][0][1]]
            on = below[0] if below and lowest > -penetration_tol_m else None
        objects.append(RestingObject(i, lowest, on))
    ok = not penetrations and all(o.on is not None for o in objects)
    return SettleCheck(ok, objects, penetrations, max_pen)
