"""Planning frees what it builds (issue 18: the planning parent's peak RSS).

Meshes are loaded as geometry alone (no texture decoded) into a bounded cache, the
target's BVH is built once per object, and every mesh a placement tried is released at
once rather than when the cyclic garbage collector gets to it — with results equal to
those of the code that did none of this (the golden digests pin whole plans; these
tests pin each piece). No memory figures here: bench/bench_floor_ab.py prints them.
"""
from __future__ import annotations

import gc
import shutil
import weakref

import numpy as np
import pytest
import trimesh
from benchmark_fixtures import MODELS

from pipeline.assets.samples import write_samples
from pipeline.core.frames import look_at_opencv
from pipeline.core.memory import trim_heap
from pipeline.geometry import spec_geometry
from pipeline.geometry.raycast import RaycastScene, release_mesh
from pipeline.geometry.spec_geometry import load_canonical_mesh
from pipeline.planning.occlusion import target_view


@pytest.fixture(scope="module")
def sample_glbs(tmp_path_factory):
    root = tmp_path_factory.mktemp("samples")
    write_samples(root)
    return sorted(root.glob("*.glb"))


def test_canonical_mesh_is_the_full_load_geometry_alone(sample_glbs):
    assert len(sample_glbs) >= 4
    for glb in sample_glbs:
        full = trimesh.load(str(glb), force="scene", process=False).to_geometry()
        mesh = load_canonical_mesh(str(glb))
        assert isinstance(full.visual, trimesh.visual.TextureVisuals)  # the file has a texture ...
        assert not isinstance(mesh.visual, trimesh.visual.TextureVisuals)  # ... the geometry none
        assert mesh.vertices.dtype == full.vertices.dtype and mesh.faces.dtype == full.faces.dtype
        assert mesh.vertices.tobytes() == full.vertices.tobytes()  # bit for bit
        assert mesh.faces.tobytes() == full.faces.tobytes()
        assert load_canonical_mesh(str(glb)) is mesh  # cached


def test_mesh_cache_is_bounded_by_bytes(sample_glbs, monkeypatch, tmp_path):
    a, b = (str(tmp_path / f"{i}.glb") for i in range(2))  # paths no other test loaded
    for src, dst in zip(sample_glbs[:2], (a, b)):
        shutil.copyfile(src, dst)
    first = load_canonical_mesh(a)
    size = first.vertices.nbytes + first.faces.nbytes
    monkeypatch.setattr(spec_geometry, "MESH_CACHE_BYTES", size)  # room for one of them
    load_canonical_mesh(b)
    again = load_canonical_mesh(a)
    assert again is not first  # dropped to make room, read again ...
    assert again.vertices.tobytes() == first.vertices.tobytes()  # ... the same geometry
    big = load_canonical_mesh(b)  # room for one: the last loaded is kept whatever its size
    assert load_canonical_mesh(b) is big
    monkeypatch.setattr(spec_geometry, "MESH_CACHE_BYTES", 1 << 30)
    load_canonical_mesh(a)
    assert load_canonical_mesh(b) is big and load_canonical_mesh(a) is load_canonical_mesh(a)


def _cast(mesh: trimesh.Trimesh) -> None:
    o = np.tile([0.0, 0.0, -5.0], (16, 1))
    d = np.tile([0.0, 0.0, 1.0], (16, 1))
    assert (mesh.ray.intersects_first(o, d) >= 0).all()  # builds the BVH


def test_release_frees_a_mesh_and_its_bvh_without_the_garbage_collector():
    enabled = gc.isenabled()
    gc.disable()
    try:
        kept = trimesh.creation.icosphere(subdivisions=3)
        _cast(kept)
        ray = weakref.ref(kept.ray)
        del kept
        assert ray() is not None  # a trimesh is a reference cycle: dropping it frees nothing

        mesh = trimesh.creation.icosphere(subdivisions=3)
        _cast(mesh)
        ray = weakref.ref(mesh.ray)
        release_mesh(mesh)
        assert ray() is None  # its BVH freed at once

        scene = RaycastScene([trimesh.creation.box(extents=(0.1, 0.1, 0.1))])
        K = np.array([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
        T = look_at_opencv(np.array([0.0, 0.0, -1.0]), np.zeros(3))
        assert (scene.render(K, T, 64, 48).depth > 0).sum() > 50
        assert scene.mesh is not None
        ray = weakref.ref(scene.mesh.ray)
        scene.release()
        assert ray() is None and scene.mesh is None
        assert not scene.render(K, T, 64, 48).depth.any()  # released: nothing left to hit
    finally:
        if enabled:
            gc.enable()
        gc.collect()


def test_target_view_with_a_shared_scene_equals_its_own():
    mesh = MODELS["mug"][0]()
    support = trimesh.creation.box(extents=(1.0, 0.02, 1.0))
    support.apply_translation((0.0, -0.01 - 0.05, 0.0))
    K = np.array([[160.0, 0, 63.5], [0, 160.0, 47.5], [0, 0, 1]])
    T_world_obj = np.eye(4)
    shared = RaycastScene([mesh])
    # views all round, one so near the object leaves the image (its silhouette is cut)
    eyes = [(0.3, 0.2, 0.1), (-0.2, 0.3, 0.25), (0.05, 0.4, -0.3), (0.0, 0.05, 0.35), (0.09, 0.02, 0.06)]
    partial = False
    for eye in eyes:
        T = look_at_opencv(np.array(eye), np.zeros(3), up=(0.0, 1.0, 0.0))
        own = target_view(mesh, T_world_obj, K, T, 128, 96, support=support)
        reused = target_view(mesh, T_world_obj, K, T, 128, 96, support=support, scene=shared)
        assert own.count_all == reused.count_all and own.count_all > 0
        for name in ("rows", "cols", "dirs", "depth"):
            a, b = getattr(own, name), getattr(reused, name)
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
        partial |= len(own.rows) < own.count_all
    assert partial  # some view sees less than the whole silhouette (cut by the border or the support)
    shared.release()


def test_trim_heap_answers_on_any_c_library():
    assert trim_heap() in (True, False)  # glibc: memory returned or not; elsewhere a no-op
