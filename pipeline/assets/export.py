"""Canonical model files of a catalog record.

* ``models/<id>/model.glb`` — the textured parts in the canonical frame, metres, one node
  per part with an identity transform (rendering: Blender, trimesh, SAPIEN read it as is).
* ``models/<id>/model.ply`` — the same vertices and triangles joined, canonical frame,
  **millimetres** (the BOP model convention: binary little-endian, ``x y z nx ny nz``
  float vertex properties, ``vertex_indices`` faces), for evaluation.

Both files hold the same vertices in the same order (parts concatenated), so
``model.ply / 1000`` equals the GLB's vertices exactly up to float32 rounding. Files are
written atomically; the record is written after them (by the caller).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.distance import cdist

from ..core.errors import InputError
from ..core.frames import canonical_points_to_bop_model
from ..core.io_utils import atomic_path
from .loading import join_parts

GLB_NAME = "model.glb"
PLY_NAME = "model.ply"


def transform_parts(parts: list[trimesh.Trimesh], T: np.ndarray) -> list[trimesh.Trimesh]:
    """Copies of ``parts`` with the similarity ``T (4, 4)`` applied (visuals kept)."""
    T = np.asarray(T, dtype=np.float64)
    out = []
    for p in parts:
        q = p.copy()
        q.apply_transform(T)
        out.append(q)
    return out


#: Points up to which the diameter is computed by exhaustive pairs (exact).
EXACT_DIAMETER_POINTS = 3000
#: Vertices above which the convex hull (qhull, ~1 s per 100k points) is skipped.
HULL_MAX_POINTS = 50_000


def extents_and_diameter(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis-aligned extents ``(3,)`` and diameter (largest vertex-to-vertex distance) of
    ``vertices (n, 3)``, same unit.

    The largest distance is reached between two convex-hull vertices, so only those are
    compared, exhaustively (exact) when there are at most :data:`EXACT_DIAMETER_POINTS`.
    For larger hulls or meshes the candidates are the extreme vertices along 500
    directions, whose best pair is refined by farthest-point steps over all vertices: a
    lower bound within a small fraction of a permille on dense meshes.
    """
    v = np.asarray(vertices, dtype=np.float64)
    extents = v.max(axis=0) - v.min(axis=0)
    candidates = v
    if len(v) > EXACT_DIAMETER_POINTS and len(v) <= HULL_MAX_POINTS:
        try:
            candidates = v[ConvexHull(v).vertices]
        except (QhullError, ValueError):  # flat or degenerate
            candidates = v
    if len(candidates) <= EXACT_DIAMETER_POINTS:
        return extents, _max_pair_distance(candidates)[0]
    v32, dirs, extreme = v.astype(np.float32), _sphere_directions(250).astype(np.float32), []
    for start in range(0, len(dirs), 50):  # blocks of 50 directions keep memory small
        proj = dirs[start:start + 50] @ v32.T  # (50, n): argmax along contiguous rows
        extreme += [np.argmax(proj, axis=1), np.argmin(proj, axis=1)]
    extreme = np.unique(np.concatenate(extreme))
    best, p = _max_pair_distance(v[extreme])
    for _ in range(8):  # farthest-point iteration from the best pair: monotone, stops early
        d = np.linalg.norm(v - p, axis=1)
        k = int(np.argmax(d))
        if d[k] <= best + 1e-15:
            break
        best, p = float(d[k]), v[k]
    return extents, best


def _sphere_directions(n: int) -> np.ndarray:
    """``(n, 3)`` unit vectors spread evenly over a sphere (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _max_pair_distance(points: np.ndarray) -> tuple[float, np.ndarray]:
    """Largest pairwise distance of ``points (n, 3)`` and one point of that pair."""
    best, where = 0.0, points[0] if len(points) else np.zeros(3)
    for start in range(0, len(points), 512):
        d = cdist(points[start:start + 512], points)
        i, j = np.unravel_index(int(np.argmax(d)), d.shape)
        if d[i, j] > best:
            best, where = float(d[i, j]), points[start + i]
    return best, where


VERSION_NAME = "model.version"


def write_model_files(model_dir: str | os.PathLike, canonical_parts: list[trimesh.Trimesh],
                      version: int = 0) -> dict[str, str]:
    """Write ``model.glb`` (m) and ``model.ply`` (mm) for parts already in the canonical
    frame (metres), then ``model.version`` (the record's ``files_version``). Returns
    ``{"glb": relpath, "ply": relpath}`` relative to the catalog root (``models/<id>/...``):
    a catalog record's ``files`` field as stored in ``catalog.json``."""
    model_dir = Path(model_dir)
    write_glb(model_dir / GLB_NAME, canonical_parts)
    write_ply_mm(model_dir / PLY_NAME, join_parts(canonical_parts))
    with atomic_path(model_dir / VERSION_NAME) as tmp:
        tmp.write_text(f"{int(version)}\n")
    rel = Path("models") / model_dir.name
    return {"glb": str(rel / GLB_NAME), "ply": str(rel / PLY_NAME)}


def files_version_on_disk(model_dir: str | os.PathLike) -> int:
    """The ``files_version`` the model files in ``model_dir`` were written for (0 for
    files written before versions existed; -1 when the marker is unreadable)."""
    p = Path(model_dir) / VERSION_NAME
    if not p.is_file():
        return 0
    try:
        return int(p.read_text().strip())
    except (OSError, ValueError):
        return -1


def write_glb(path: str | os.PathLike, parts: list[trimesh.Trimesh]) -> None:
    """A GLB of ``parts`` (each its own node, identity transform), written atomically."""
    scene = trimesh.Scene()
    for i, p in enumerate(parts):
        scene.add_geometry(p, geom_name=f"part_{i:03d}", node_name=f"part_{i:03d}")
    data = scene.export(file_type="glb")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_ply_mm(path: str | os.PathLike, mesh_m: trimesh.Trimesh) -> None:
    """Binary PLY of ``mesh_m`` (metres) in millimetres with vertex normals (BOP style)."""
    v_mm = canonical_points_to_bop_model(mesh_m.vertices)
    normals = np.asarray(trimesh.Trimesh(mesh_m.vertices, mesh_m.faces, process=False).vertex_normals)
    faces = np.asarray(mesh_m.faces, dtype=np.int32)
    vert = np.empty(len(v_mm), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                      ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")])
    vert["x"], vert["y"], vert["z"] = v_mm.T
    vert["nx"], vert["ny"], vert["nz"] = normals.T
    face = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = faces
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment poseforge canonical model, millimetres\n"
        f"element vertex {len(vert)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        f"element face {len(face)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(vert.tobytes())
            f.write(face.tobytes())


def read_ply_mm(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(n, 3)`` mm and faces ``(m, 3)`` of a model PLY (any PLY trimesh reads).
    A file holding no triangle mesh (a point cloud) raises :class:`InputError`."""
    mesh = trimesh.load(str(path), process=False, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError(f"not a triangle mesh (trimesh read a {type(mesh).__name__})", path)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def load_glb_parts(path: str | os.PathLike) -> list[trimesh.Trimesh]:
    """Parts of a catalog ``model.glb`` (node transforms baked), visuals kept."""
    scene = trimesh.load(str(path), force="scene", process=False)
    if not isinstance(scene, trimesh.Scene):  # force="scene" promises one; the stubs say Geometry
        raise InputError(f"not a scene (trimesh read a {type(scene).__name__})", path)
    parts = []
    # the GLB writer names nodes part_000, part_001 ...: sorted names keep the vertex order
    for node in sorted(scene.graph.nodes_geometry):
        T, name = scene.graph[node]
        g = scene.geometry[name].copy()
        if not np.allclose(T, np.eye(4)):
            g.apply_transform(T)
        parts.append(g)
    return parts
