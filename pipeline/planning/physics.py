"""Physics placement (``placement.mode: physics``): objects dropped onto the floor with
Blender's rigid-body simulation, settled poses recorded in the scene specs, then
checked here with meshes.

* :func:`collision_parts` — convex pieces of a model: the connected pieces of its
  geometry welded by position (:func:`collision_geometry`; visuals are never split or
  copied, so an unwelded or UV-split textured model is one piece and costs no texture
  copies), each piece's hull; concave watertight pieces decomposed with CoACD
  (seeded; :func:`cached_collision_parts` keeps them on disk); flat, linear and
  point-like pieces as thin slabs / boxes (never a QhullError); at most
  :data:`MAX_PARTS` (small pieces merged into their nearest neighbours).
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
import tempfile
import weakref
from collections import OrderedDict
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from ..core.blender_jobs import run_batch_job
from ..core.errors import PoseforgeError
from ..core.io_utils import read_json, write_json

REST_TOL_M = 0.002
PENETRATION_TOL_M = 0.001
#: At most this many convex pieces per object (more components are merged).
MAX_PARTS = 16
#: Vertices closer than this fraction of the model's size are one vertex when welding.
WELD_REL = 1e-7
#: A part thinner than this fraction of the model's size is flat (no volume to hull).
FLAT_REL = 1e-6
#: Half thickness (m) of the slab a flat part collides as (at most 1 % of the model's size).
SLAB_HALF_M = 2.5e-4
#: A watertight piece whose volume is below this fraction of its hull's is decomposed.
CONCAVE_RATIO = 0.85
#: Pieces with more faces than this are not decomposed (their hull; CoACD is slow there).
DECOMPOSE_MAX_FACES = 20000
#: CoACD settings (fixed: the settle cache is keyed by the parts; seeded, deterministic).
COACD_SETTINGS = {"threshold": 0.1, "resolution": 500, "mcts_iterations": 30, "mcts_nodes": 10,
                  "mcts_max_depth": 2, "preprocess_mode": "off", "seed": 0}
#: Closed components tested one by one for interpenetration (more: tested as one mesh).
MAX_INSIDE_COMPONENTS = 64
#: More connected pieces than this are first joined on a coarse grid (see :func:`_merge_into_neighbours`).
PRE_MERGE_GROUPS = 512
_GEOMETRY_CACHE_SIZE = 64


@dataclass
class CollisionGeometry:
    """What the physics planner keeps of a model: ``mesh`` its geometry alone (no
    visuals), vertices welded by position (within :data:`WELD_REL` of its size);
    ``face_labels (F,)`` the connected piece of every face (faces joined across
    manifold edges, as :meth:`trimesh.Trimesh.split` joins them: two solids meeting at
    an edge stay two), pieces numbered in order of their first face."""

    mesh: trimesh.Trimesh
    face_labels: np.ndarray

    @property
    def n_components(self) -> int:
        """How many connected pieces."""
        return int(self.face_labels.max()) + 1 if len(self.face_labels) else 0

    @property
    def scale(self) -> float:
        """Size (m) of the model: its bounding-box diagonal (0 for a point)."""
        return float(np.linalg.norm(np.ptp(self.mesh.vertices, axis=0))) if len(self.mesh.vertices) else 0.0

    def components(self) -> list[np.ndarray]:
        """Welded vertex indices ``[(k,) int]`` of each piece (vertices no face uses
        belong to none)."""
        faces = np.asarray(self.mesh.faces)
        order = np.argsort(self.face_labels, kind="stable")
        cuts = np.flatnonzero(np.diff(self.face_labels[order])) + 1
        return [np.unique(faces[g]) for g in np.split(order, cuts)] if len(order) else []

    def pieces(self) -> list[trimesh.Trimesh]:
        """Each piece as its own geometry-only mesh (the whole mesh when one)."""
        if self.n_components <= 1:
            return [self.mesh]
        return [_submesh(self.mesh, self.face_labels == k) for k in range(self.n_components)]

    @cached_property
    def closed(self) -> list[trimesh.Trimesh]:
        """The watertight pieces (every edge shared by two faces), for inside tests: one
        mesh each, or one mesh of them all beyond :data:`MAX_INSIDE_COMPONENTS`."""
        faces = np.asarray(self.mesh.faces)
        if not len(faces):
            return []
        # an edge is counted within its own piece (two solids may share one)
        edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        keyed = np.column_stack([np.repeat(self.face_labels, 3), edges])
        _, inverse, counts = np.unique(keyed, axis=0, return_inverse=True, return_counts=True)
        face_ok = (counts[inverse.reshape(-1)] == 2).reshape(-1, 3).all(axis=1)
        bad = np.zeros(self.n_components, dtype=bool)
        np.logical_or.at(bad, self.face_labels, ~face_ok)
        keep = np.flatnonzero(~bad)
        if len(keep) > MAX_INSIDE_COMPONENTS:
            return [_submesh(self.mesh, ~bad[self.face_labels])]
        return [_submesh(self.mesh, self.face_labels == k) for k in keep]


def _submesh(mesh: trimesh.Trimesh, face_mask: np.ndarray) -> trimesh.Trimesh:
    """The faces ``face_mask (F,) bool`` of a geometry-only mesh with just their vertices."""
    used, inverse = np.unique(np.asarray(mesh.faces)[face_mask], return_inverse=True)
    return trimesh.Trimesh(np.asarray(mesh.vertices)[used], inverse.reshape(-1, 3), process=False)


_GEOMETRY_CACHE: OrderedDict[int, tuple[weakref.ref, CollisionGeometry]] = OrderedDict()


def collision_geometry(mesh: trimesh.Trimesh) -> CollisionGeometry:
    """The welded, geometry-only copy of ``mesh`` and its connected pieces (memoised for
    the last :data:`_GEOMETRY_CACHE_SIZE` meshes; never a copy of a texture: visuals are
    not split, not copied, not kept)."""
    key = id(mesh)
    hit = _GEOMETRY_CACHE.get(key)
    if hit is not None and hit[0]() is mesh:
        _GEOMETRY_CACHE.move_to_end(key)
        return hit[1]
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    geom = trimesh.Trimesh(v, f, process=False)
    size = float(np.linalg.norm(np.ptp(v, axis=0))) if len(v) else 0.0
    if size > 0:
        geom.merge_vertices(digits_vertex=int(max(0, -math.floor(math.log10(WELD_REL * size)))))
    labels = trimesh.graph.connected_component_labels(geom.face_adjacency, node_count=len(geom.faces))
    # renumber in order of first face (deterministic, independent of the graph library)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    out = CollisionGeometry(geom, rank[inverse.reshape(-1)] if len(labels) else np.zeros(0, dtype=np.int64))
    _GEOMETRY_CACHE[key] = (weakref.ref(mesh), out)
    while len(_GEOMETRY_CACHE) > _GEOMETRY_CACHE_SIZE:  # bounded: primitives are new meshes in every scene
        _GEOMETRY_CACHE.popitem(last=False)
    return out


def convex_proxy(points: np.ndarray, scale: float) -> np.ndarray:
    """Vertices ``(k, 3)`` of a convex shape with volume around ``points (n, 3)`` m: their
    convex hull; for flat points (thinner than :data:`FLAT_REL` of ``scale`` m) their
    planar hull as a slab; a segment as a thin box; a point as a small cube. Slabs are
    :data:`SLAB_HALF_M` (at most 1 % of ``scale``, at least 1e-9 m) thick on each side."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    half = max(min(SLAB_HALF_M, 0.01 * scale), 1e-9)
    centre = pts.mean(axis=0)
    # principal axes: extents along them say how many dimensions the points span
    _, vecs = np.linalg.eigh((pts - centre).T @ (pts - centre))
    axes = vecs[:, ::-1].T  # rows: principal axes, widest first
    local = (pts - centre) @ axes.T
    extent = np.ptp(local, axis=0)
    dims = int((extent > FLAT_REL * max(scale, float(extent.max()), 1e-300)).sum())
    if dims == 3:
        try:
            return pts[np.sort(ConvexHull(pts).vertices)]
        except QhullError:
            dims = 2  # nearly flat for qhull: a slab
    if dims == 2:
        try:
            outline = local[np.sort(ConvexHull(local[:, :2]).vertices), :2]
        except QhullError:
            dims = 1
    if dims <= 1:  # a segment along the first axis (or a point): a box
        lo = local[:, 0].min() if dims else 0.0
        hi = local[:, 0].max() if dims else 0.0
        outline = np.array([[lo, -half], [hi, -half], [hi, half], [lo, half]])
        if not dims:
            outline[:, 0] += np.array([-half, half, half, -half])
    slab = np.concatenate([np.column_stack([outline, np.full(len(outline), s)]) for s in (-half, half)])
    return centre + slab @ axes


def _merge_into_neighbours(groups: list[np.ndarray], points: np.ndarray, max_parts: int) -> list[np.ndarray]:
    """At most ``max_parts`` groups of vertex indices: the smallest group (bounding-box
    diagonal) joins the group whose bounding box is nearest, until few enough. Beyond
    :data:`PRE_MERGE_GROUPS` groups, those whose box centres share a cell of a coarse
    grid over the model are joined first (the greedy merge is O(n²))."""
    if len(groups) <= max_parts:
        return groups
    lo = np.array([points[g].min(axis=0) for g in groups])
    hi = np.array([points[g].max(axis=0) for g in groups])
    if len(groups) > PRE_MERGE_GROUPS:
        k = math.ceil(PRE_MERGE_GROUPS ** (1.0 / 3.0))
        c = (lo + hi) / 2.0
        span = np.maximum(np.ptp(c, axis=0), 1e-300)
        cell = np.clip(np.floor((c - c.min(axis=0)) / span * k), 0, k - 1).astype(np.int64)
        _, first, inverse = np.unique(cell, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        cells = np.argsort(first, kind="stable")  # cells in order of their first group
        rank = np.empty(len(cells), dtype=np.int64)
        rank[cells] = np.arange(len(cells))
        joined: list[list[np.ndarray]] = [[] for _ in cells]
        for g, r in zip(groups, rank[inverse], strict=True):
            joined[r].append(g)
        groups = [np.concatenate(j) for j in joined]
        if len(groups) <= max_parts:
            return groups
        lo = np.array([points[g].min(axis=0) for g in groups])
        hi = np.array([points[g].max(axis=0) for g in groups])
    members: list[list[int]] = [[k] for k in range(len(groups))]
    size2 = ((hi - lo) ** 2).sum(axis=1)  # squared diagonals; inf once merged away
    for _ in range(len(groups) - max_parts):
        i = int(np.argmin(size2))
        size2[i] = np.inf
        d = np.maximum(0.0, np.maximum(lo[i] - hi, lo - hi[i]))
        gap2 = (d * d).sum(axis=1)
        gap2[np.isinf(size2)] = np.inf  # itself and the groups already merged away
        j = int(np.argmin(gap2))
        lo[j], hi[j] = np.minimum(lo[i], lo[j]), np.maximum(hi[i], hi[j])
        size2[j] = float(((hi[j] - lo[j]) ** 2).sum())
        members[j] += members[i]
    return [np.concatenate([groups[k] for k in members[j]]) for j in np.flatnonzero(np.isfinite(size2))]


def is_concave(piece: trimesh.Trimesh) -> bool:
    """Whether a piece is worth decomposing: watertight, at most
    :data:`DECOMPOSE_MAX_FACES` faces, volume below :data:`CONCAVE_RATIO` of its hull's."""
    from scipy.spatial import ConvexHull, QhullError

    if len(piece.faces) > DECOMPOSE_MAX_FACES or not piece.is_watertight:
        return False
    try:
        hull_volume = float(ConvexHull(np.asarray(piece.vertices)).volume)
    except QhullError:  # flat (a closed sheet): nothing to decompose
        return False
    return hull_volume > 0 and abs(float(piece.volume)) < CONCAVE_RATIO * hull_volume


def convex_decomposition(piece: trimesh.Trimesh, max_hulls: int) -> list[np.ndarray] | None:
    """Convex pieces ``[(k, 3)]`` (m) of a watertight ``piece``: CoACD
    (:data:`COACD_SETTINGS`, seeded: the same pieces every run), at most ``max_hulls``;
    ``None`` when it gives none."""
    try:
        import coacd
    except ImportError:  # a dependency of poseforge: the install is incomplete
        raise PoseforgeError("coacd is not importable: reinstall poseforge (pip install coacd)") from None
    coacd.set_log_level("error")
    hulls = coacd.run_coacd(coacd.Mesh(np.asarray(piece.vertices), np.asarray(piece.faces)),
                            max_convex_hull=int(max_hulls), **COACD_SETTINGS)
    return [np.asarray(v, dtype=np.float64) for v, _ in hulls] or None


def collision_parts(mesh: trimesh.Trimesh, max_parts: int = MAX_PARTS) -> list[np.ndarray]:
    """Convex pieces ``[(k, 3) hull vertices]`` (mesh frame, m) for the simulation.

    Pieces are the connected components of the welded geometry (:func:`collision_geometry`;
    visuals play no part). A concave piece (:func:`is_concave`) is decomposed with CoACD
    (:func:`convex_decomposition`) when the parts budget allows (its spare shared among
    the concave pieces); every other piece collides as its convex hull, a flat, linear
    or point-like one as a thin slab or box (:func:`convex_proxy`: such parts still
    collide, and no QhullError). Beyond ``max_parts`` pieces the smallest are merged into
    their nearest neighbours (one hull of both), so the count stays bounded whatever the
    mesh."""
    geom = collision_geometry(mesh)
    points, scale = np.asarray(geom.mesh.vertices), geom.scale
    if not len(points):
        return [convex_proxy(np.zeros((1, 3)), 0.0)]
    groups = _merge_into_neighbours(geom.components(), points, max_parts) or [np.arange(len(points))]
    spare = max_parts - len(groups)
    if spare <= 0:
        return [convex_proxy(points[g], scale) for g in groups]
    # fewer pieces than the budget: the concave ones may use the rest
    pieces = geom.pieces()
    concave = [is_concave(p) for p in pieces]
    share = 1 + spare // max(1, sum(concave))
    parts: list[np.ndarray] = []
    for g, piece, decompose in zip(groups, pieces, concave, strict=True):
        split = convex_decomposition(piece, share) if decompose and share > 1 else None
        parts += [convex_proxy(h, scale) for h in split] if split else [convex_proxy(points[g], scale)]
    return parts


def _parts_digest(geom: CollisionGeometry, max_parts: int) -> str:
    """sha256 (32 hex) of a welded geometry and every setting its parts depend on."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        coacd_version = version("coacd")
    except PackageNotFoundError:
        coacd_version = None
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(geom.mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(geom.mesh.faces, dtype=np.int64).tobytes())
    h.update(json.dumps({"max_parts": max_parts, "coacd": coacd_version, "settings": COACD_SETTINGS,
                         "concave": CONCAVE_RATIO, "flat": FLAT_REL, "slab": SLAB_HALF_M,
                         "decompose_max_faces": DECOMPOSE_MAX_FACES, "pre_merge": PRE_MERGE_GROUPS},
                        sort_keys=True).encode())
    return h.hexdigest()[:32]


def cached_collision_parts(mesh: trimesh.Trimesh, cache_dir: str | Path, max_parts: int = MAX_PARTS) -> list[np.ndarray]:
    """:func:`collision_parts`, kept in ``cache_dir/<digest>.json`` (the digest of the
    welded geometry and the settings): a decomposition is computed once per model, and
    a rerun (resume) reads it. A damaged entry is computed again."""
    path = Path(cache_dir) / f"{_parts_digest(collision_geometry(mesh), max_parts)}.json"
    if path.is_file():
        try:
            return [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in read_json(path)["parts"]]
        except Exception:
            pass  # computed again below
    parts = collision_parts(mesh, max_parts)
    write_json(path, {"parts": [p.tolist() for p in parts]})
    return parts


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return trimesh.transformations.quaternion_matrix(q)


def _sphere_centre(mesh: trimesh.Trimesh) -> np.ndarray:
    """Centre ``(3,)`` (mesh frame, m) of the smallest sphere around the mesh; its
    bounding-box centre where that fails (flat or collinear vertices)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if len(v) > 3:
        try:
            with np.errstate(divide="ignore", invalid="ignore"):  # flat vertices: it fails, below
                centre = np.asarray(mesh.bounding_sphere.primitive.center, dtype=np.float64)
            if np.isfinite(centre).all():
                return centre
        except Exception:  # scipy's Voronoi diagram needs vertices spanning 3D
            pass
    return (v.min(axis=0) + v.max(axis=0)) / 2.0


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
        c_local = _sphere_centre(m)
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
    entries); raises :class:`~pipeline.core.blender_jobs.BatchJobError` (a
    :class:`PoseforgeError`) with the job's one-line reason when it fails."""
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
            run_batch_job("physics", [req, res], blender, timeout_s=timeout_s, outputs=[res])
            out = json.loads(res.read_text())["scenes"]
        for (d, _), r in zip(todo, out, strict=True):
            write_json(cache_dir / f"{d}.json", r)
            results[d] = r
    return [SettleResult.from_dict(results[d]) for d in digests]


def _components(mesh: trimesh.Trimesh) -> list:
    """Watertight components of the welded geometry (inside tests need closed surfaces)."""
    return collision_geometry(mesh).closed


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
