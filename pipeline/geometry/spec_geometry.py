"""The geometry of a scene spec as trimesh meshes, for ray casting in ``pipeline/``.

Primitive shapes are built here exactly as the Blender executor builds them
(``size`` = full extents along canonical x, y, z; cylinders along +y), so ray-cast
masks and Blender's passes describe the same solids.
"""
from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Iterable, Sequence

import numpy as np
import trimesh

from ..core.errors import InputError
from ..scene.scene_spec import ObjectSpec, SceneSpec
from .raycast import RaycastScene

#: Segments of primitive cylinders and spheres (the executor uses the same counts).
CYLINDER_SEGMENTS = 64
SPHERE_SUBDIVISIONS = 3


#: The most geometry :func:`load_canonical_mesh` keeps cached (bytes of vertices and
#: faces; the last mesh loaded is kept whatever its size), so a process's memory does
#: not grow with the number of models it has seen.
MESH_CACHE_BYTES = 64 * 2**20
#: ... and at most this many meshes.
MESH_CACHE_COUNT = 64
_MESH_CACHE: OrderedDict[tuple, trimesh.Trimesh] = OrderedDict()


def load_canonical_mesh(path: str) -> trimesh.Trimesh:
    """The geometry of a catalog ``model.glb`` (canonical frame, metres) as one mesh:
    vertices and faces only (materials and textures are never decoded: nothing in
    ``pipeline/`` that casts rays, places or samples needs them). Cached by path and
    file version (inode, size, mtime: atomic rewrites get a new inode), so a model
    rewritten by ``annotate`` is read again; the cache is bounded by
    :data:`MESH_CACHE_BYTES` / :data:`MESH_CACHE_COUNT` (least recently used dropped).
    Callers must not modify the mesh (copy it first)."""
    try:
        st = os.stat(path)
    except OSError:
        raise InputError("model file not found", path) from None
    key = (str(path), st.st_ino, st.st_size, st.st_mtime_ns)
    mesh = _MESH_CACHE.get(key)
    if mesh is not None:
        _MESH_CACHE.move_to_end(key)
        return mesh
    mesh = _load_geometry(str(path))
    _MESH_CACHE[key] = mesh
    while len(_MESH_CACHE) > 1 and (len(_MESH_CACHE) > MESH_CACHE_COUNT
                                    or sum(_mesh_bytes(m) for m in _MESH_CACHE.values()) > MESH_CACHE_BYTES):
        _MESH_CACHE.popitem(last=False)
    return mesh


def clear_mesh_cache() -> None:
    """Forget every mesh :func:`load_canonical_mesh` cached (as in a fresh process)."""
    _MESH_CACHE.clear()


def _mesh_bytes(mesh: trimesh.Trimesh) -> int:
    return int(np.asarray(mesh.vertices).nbytes + np.asarray(mesh.faces).nbytes)


def _load_geometry(path: str) -> trimesh.Trimesh:
    try:
        loaded = trimesh.load(path, force="scene", process=False, skip_materials=True)
    except Exception as e:
        raise InputError(f"cannot load model: {e}", path) from None
    mesh = loaded.to_geometry() if isinstance(loaded, trimesh.Scene) else loaded
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError("model has no triangles", path)
    # geometry alone: no vertex colours or other attributes ride along in the cache
    return trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64),
                           process=False)


def primitive_mesh(shape: str, size: Sequence[float]) -> trimesh.Trimesh:
    """Primitive ``box`` / ``cylinder`` / ``sphere`` of full extents ``size (3,)``
    metres, centred at its origin; :class:`InputError` for another shape."""
    sx, sy, sz = (float(v) for v in size)
    if shape == "box":
        return trimesh.creation.box(extents=(sx, sy, sz))
    if shape == "cylinder":
        m = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=CYLINDER_SEGMENTS)  # along z
        m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # z → y
        m.apply_scale((sx, sy, sz))
        return m
    if shape == "sphere":
        m = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=0.5)
        m.apply_scale((sx, sy, sz))
        return m
    raise InputError(f"unknown primitive shape {shape!r}")


def object_mesh(obj: ObjectSpec) -> trimesh.Trimesh:
    """Mesh of one spec object in its own (canonical) frame."""
    if obj.source == "catalog":
        return load_canonical_mesh(str(obj.mesh_path))
    if obj.shape is None or obj.size is None:  # SceneSpec.validate refuses these too
        raise InputError(f"scene spec object {obj.instance_id}: primitive needs shape box|cylinder|sphere and size")
    return primitive_mesh(obj.shape, obj.size)


def support_mesh(spec: SceneSpec) -> trimesh.Trimesh | None:
    """The support surface as a box in world coordinates (top face at y = height)."""
    s = spec.support
    if s is None:
        return None
    sx, th, sz = (float(v) for v in s.size)
    m = trimesh.creation.box(extents=(sx, th, sz))
    m.apply_translation((0.0, float(s.height) - th / 2.0, 0.0))
    return m


def raycast_scene_for_spec(
    spec: SceneSpec, roles: Iterable[str] | None = None, include_support: bool = True
) -> RaycastScene:
    """A :class:`RaycastScene` of the spec's objects (instance ids as in the spec; the
    support surface, when included, has id 0 so it occludes but is never an instance)."""
    wanted = None if roles is None else set(roles)
    meshes, transforms, ids = [], [], []
    for obj in spec.objects:
        if wanted is not None and obj.role not in wanted:
            continue
        meshes.append(object_mesh(obj))
        transforms.append(np.asarray(obj.T_world_object, dtype=np.float64))
        ids.append(obj.instance_id)
    support = support_mesh(spec) if include_support else None
    if support is not None:
        meshes.append(support)
        transforms.append(np.eye(4))
        ids.append(0)
    return RaycastScene(meshes, transforms, ids)
