"""Physics placement: the settle check against analytic layouts (no Blender), and
real drops (Blender rigid bodies in a worker subprocess) whose settled poses pass an
independent mesh test — every object resting on the floor or on another object, none
below the floor, no two interpenetrating — and are cached (re-planning re-simulates
nothing and gives the same specs). Collision parts of bad-but-real geometry
(tests/messy_geometry.py, pybullet_data's meshes) against analytic shapes and hull
coverage, and the memory of planning a many-piece textured mesh."""
from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import messy_geometry as mg
import numpy as np
import pytest
import trimesh
from dr_fixtures import make_dr_catalog
from heldout_meshes import pybullet_data_path
from scipy.spatial import ConvexHull

from pipeline.geometry.spec_geometry import object_mesh
from pipeline.planning.dr import dr_recipe, plan_dr
from pipeline.planning.physics import (
    MAX_PARTS,
    SLAB_HALF_M,
    cached_collision_parts,
    check_settled,
    collision_geometry,
    collision_parts,
    drop_poses,
    penetration_depth,
    surface_gap,
)
from pipeline.planning.placement import stable_poses


def _at(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


BOX = trimesh.creation.box(extents=(0.1, 0.1, 0.1))


def test_penetration_depth_of_overlapping_boxes():
    for overlap in (0.0005, 0.003, 0.02):
        d = penetration_depth(BOX, _at(0.1 - overlap, 0.05), BOX, _at(0.0, 0.05))
        assert d == pytest.approx(overlap, abs=2e-4), overlap
    assert penetration_depth(BOX, _at(0.101, 0.05), BOX, _at(0.0, 0.05)) == 0.0


def test_settle_check_against_known_layouts():
    # side by side on the floor, touching: ok
    r = check_settled([BOX, BOX], [_at(0, 0.05), _at(0.1, 0.05)])
    assert r.ok and [o.on for o in r.objects] == ["floor", "floor"] and r.max_penetration_m < 1e-4
    # stacked: the top box rests on the bottom one (index 0)
    r = check_settled([BOX, BOX], [_at(0, 0.05), _at(0.02, 0.1505)])
    assert r.ok and [o.on for o in r.objects] == ["floor", 0] and r.stacked == 1 and r.not_resting == []
    # floating 5 mm above the floor: not resting
    r = check_settled([BOX], [_at(0, 0.055)])
    assert not r.ok and r.objects[0].on is None and r.objects[0].lowest_m == pytest.approx(0.005)
    assert r.not_resting == [0]
    # sunk 3 mm into the floor: not resting either
    assert not check_settled([BOX], [_at(0, 0.047)]).ok
    # interpenetrating by 3 mm: reported with its depth
    r = check_settled([BOX, BOX], [_at(0, 0.05), _at(0.097, 0.05)])
    assert not r.ok and r.penetrations[0].depth_m == pytest.approx(0.003, abs=2e-4)
    # the JSON form keeps the dict layout the placement log had
    d = json.loads(json.dumps(r.to_dict()))
    assert list(d) == ["ok", "objects", "penetrations", "max_penetration_m"]
    assert d["penetrations"] == [{"a": 0, "b": 1, "depth_m": r.penetrations[0].depth_m}]
    assert list(d["objects"][0]) == ["index", "lowest_m", "on"] and d["objects"][1]["index"] == 1


def test_collision_parts_and_drop_poses():
    a = trimesh.creation.box(extents=(0.12, 0.04, 0.07))
    b = trimesh.creation.box(extents=(0.04, 0.08, 0.07))
    b.apply_translation((0.04, 0.06, 0.0))
    lpart = trimesh.util.concatenate([a, b])
    assert len(collision_parts(lpart)) == 2 and len(collision_parts(BOX)) == 1  # convex pieces, not one hull
    meshes = [BOX, lpart, BOX, lpart]
    Ts = drop_poses(meshes, np.random.default_rng(0), 0.05)
    for i, (m, T) in enumerate(zip(meshes, Ts, strict=True)):
        v = trimesh.transform_points(m.vertices, T)
        assert v[:, 1].min() > 0  # above the floor
        for j in range(i):  # start poses never overlap
            assert penetration_depth(m, T, meshes[j], Ts[j]) == 0.0


@pytest.mark.blender
def test_physics_drop_settles_cleanly_and_is_cached(tmp_path):
    cat = make_dr_catalog(tmp_path / "catalog")
    overrides = {"scenes_per_object": 2, "views.n_views": 2, "camera.resolution": [64, 48], "variants.pool": 3,
                 "variants.texture_size": 64, "placement.mode": "physics"}
    plan = plan_dr(cat, tmp_path / "ds" / "models_textured", overrides=overrides, record_ids=["lpart", "mug"])
    log = plan.metadata.placement.scenes
    assert len(log) == 4 and all(e["ok"] for e in log), log
    touching = 0
    for spec in [s for s in plan.specs if s.frame["im_id"] == 0]:
        assert spec.frame["tags"]["placement"] == "physics"
        objs = [o for o in spec.objects if o.instance_id not in spec.frame["tags"]["wall_instance_ids"]]
        meshes = [object_mesh(o) for o in objs]
        Ts = [np.asarray(o.T_world_object) for o in objs]
        for m, T in zip(meshes, Ts, strict=True):  # rotations stay rotations
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5)
        check = check_settled(meshes, Ts)
        assert check.ok, check
        assert check.max_penetration_m <= 0.001
        for o in check.objects:
            assert -0.001 <= o.lowest_m  # nothing below the floor
        # contact happens (the separated layout never lets two objects touch)
        boxes = [(lambda v: (v.min(0) - 0.002, v.max(0) + 0.002))(trimesh.transform_points(m.vertices, T))
                 for m, T in zip(meshes, Ts, strict=True)]
        near = [(i, j) for i in range(len(objs)) for j in range(i + 1, len(objs))
                if np.all(boxes[i][0] <= boxes[j][1]) and np.all(boxes[j][0] <= boxes[i][1])]
        touching += sum(1 for i, j in near if surface_gap(meshes[i], Ts[i], meshes[j], Ts[j], n_samples=300) <= 0.002)
    assert touching >= 1
    # re-planning reads the cached settled poses: identical specs, no simulation
    again = plan_dr(cat, tmp_path / "ds" / "models_textured", overrides=overrides, record_ids=["lpart", "mug"])
    assert [s.to_dict() for s in again.specs] == [s.to_dict() for s in plan.specs]


# --- collision parts of real-world geometry (tests/messy_geometry.py) ---------------------
def _hull_inside(hull_points, pts, tol):
    """Which of ``pts (n, 3)`` lie inside the convex hull of ``hull_points`` (within ``tol`` m)."""
    eq = ConvexHull(hull_points).equations
    return (pts @ eq[:, :3].T + eq[:, 3] <= tol).all(axis=1)


def _covered(parts, pts, tol=1e-9):
    """Whether every point lies inside at least one part's hull."""
    inside = np.zeros(len(pts), dtype=bool)
    for p in parts:
        inside |= _hull_inside(p, np.asarray(pts), tol)
    return bool(inside.all())


def test_unwelded_and_uv_split_models_are_one_welded_part():
    box = mg.box_textured(0.1)
    assert len(box.vertices) == 24 and len(box.split(only_watertight=False)) == 6  # as the Khronos BoxTextured
    parts = collision_parts(box)
    corners = np.array(sorted(itertools.product((-0.05, 0.05), repeat=3)))
    assert len(parts) == 1 and np.allclose(np.array(sorted(map(tuple, parts[0]))), corners)
    duck = mg.duck_like()
    assert len(duck.split(only_watertight=False)) == 10  # as the Khronos Duck at its UV seams
    parts = collision_parts(duck)
    assert len(parts) == 1 and _covered(parts, duck.vertices)
    assert ConvexHull(parts[0]).volume == pytest.approx(ConvexHull(duck.vertices).volume, rel=1e-9)
    fuze = mg.fuze_like()
    assert min(len(p.vertices) for p in fuze.split(only_watertight=False)) == 3  # trimesh's fuze.obj: a 3-vertex piece
    parts = collision_parts(fuze)
    assert len(parts) == 1 and _covered(parts, fuze.vertices)
    # the planner keeps geometry alone: no texture rides along with the collision mesh
    assert not isinstance(collision_geometry(duck).mesh.visual, trimesh.visual.TextureVisuals)


def test_degenerate_parts_collide_as_thin_slabs():
    half = SLAB_HALF_M
    (plate,) = collision_parts(mg.zero_thickness_plane((0.2, 0.15)))
    assert len(plate) == 8 and np.allclose(np.ptp(plate, axis=0), (0.2, 2 * half, 0.15))
    assert ConvexHull(plate).volume == pytest.approx(0.2 * 0.15 * 2 * half, rel=1e-6)
    soup = mg.triangle_soup(200)
    parts = collision_parts(soup)
    assert 1 < len(parts) <= MAX_PARTS and _covered(parts, soup.vertices)
    assert all(ConvexHull(p).volume > 0 for p in parts)  # every part a solid for Bullet
    # box + 3 points + a needle; the 5 vertices no face uses are no part
    parts = collision_parts(mg.point_parts(0.08))
    assert len(parts) == 5 and all(ConvexHull(p).volume > 0 for p in parts)
    extents = sorted(tuple(np.round(np.sort(np.ptp(p, axis=0)), 9)) for p in parts)
    assert extents == sorted([(2 * half,) * 3] * 3 + [(2 * half, 2 * half, 0.06), (0.08,) * 3])
    # the smallest inputs: one triangle, collinear points, one point, no faces at all
    for v, f in (([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2]]), ([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], [[0, 1, 2]]),
                 ([[0.1, 0.2, 0.3]] * 3, [[0, 1, 2]]), ([[0, 0, 0], [1, 1, 1]], np.zeros((0, 3), dtype=int))):
        parts = collision_parts(trimesh.Trimesh(v, f, process=False))
        assert len(parts) == 1 and ConvexHull(parts[0]).volume > 0 and _covered(parts, np.asarray(v, float), 1e-9)


def test_non_manifold_open_and_extreme_scale_meshes():
    parts = collision_parts(mg.non_manifold(0.1))  # 3 fins on one edge, 2 cubes sharing an edge
    volumes = sorted(ConvexHull(p).volume for p in parts)
    assert len(parts) == 5 and volumes[-2:] == pytest.approx([0.05 ** 3] * 2, rel=1e-9)
    assert volumes[:3] == pytest.approx([0.1 * 0.1 * 2 * SLAB_HALF_M] * 3, rel=1e-6)
    bowl = mg.open_bowl()
    parts = collision_parts(bowl)
    assert len(parts) == 1 and _covered(parts, bowl.vertices)
    huge, tiny = mg.huge_km(), mg.tiny_um()
    assert len(collision_parts(huge)) == 1 and np.allclose(np.ptp(collision_parts(huge)[0], axis=0), (2000, 1000, 500))
    # welding is relative to the size: a 5 µm sphere keeps its 162 vertices, and an
    # unwelded copy of it (every triangle its own vertices) welds back to them
    soup = trimesh.Trimesh(tiny.vertices[tiny.faces.reshape(-1)], np.arange(3 * len(tiny.faces)).reshape(-1, 3),
                           process=False)
    for m in (tiny, soup):
        g = collision_geometry(m)
        assert len(g.mesh.vertices) == 162 and g.n_components == 1
        (part,) = collision_parts(m)
        assert len(part) == 162 and _covered([part], tiny.vertices, 1e-15)


def test_many_components_stay_at_most_max_parts():
    for n in (600, 10000):
        m = mg.many_components_textured(n, texture_px=16)
        assert collision_geometry(m).n_components == n
        parts = collision_parts(m)
        assert len(parts) == MAX_PARTS and _covered(parts, m.vertices)


def test_concave_piece_is_decomposed_deterministically():
    u = mg.concave_u(0.12)
    assert collision_geometry(u).n_components == 1 and u.is_watertight
    parts = collision_parts(u)
    assert 2 <= len(parts) <= MAX_PARTS
    hull = ConvexHull(u.vertices).volume
    assert sum(ConvexHull(p).volume for p in parts) < 0.8 * hull  # a single hull is 1.6x the U
    samples, _ = trimesh.sample.sample_surface(u, 2000, seed=0)
    assert _covered(parts, samples, 0.02 * 0.12)  # CoACD's hulls approximate the surface
    gap = np.array([[0.0, 0.03, 0.0]])  # between the uprights: inside the hull, outside the U
    assert _hull_inside(u.vertices, gap, 0.0).all() and not any(_hull_inside(p, gap, 0.0).any() for p in parts)
    again = collision_parts(u)  # seeded: the same pieces (the settle cache is keyed by them)
    assert len(again) == len(parts) and all(np.array_equal(a, b) for a, b in zip(again, parts, strict=True))


def test_penetration_of_unwelded_cubes_is_measured():
    # BoxTextured-like cubes: six open plates each before welding (no inside to test)
    a, b = mg.box_textured(0.1), mg.box_textured(0.1)
    for overlap in (0.003, 0.02):
        d = penetration_depth(a, _at(0.1 - overlap, 0.05), b, _at(0.0, 0.05))
        assert d == pytest.approx(overlap, abs=2e-4)
    r = check_settled([a, b], [_at(0, 0.05), _at(0.097, 0.05)])
    assert not r.ok and r.penetrations[0].depth_m == pytest.approx(0.003, abs=2e-4)


def test_cached_collision_parts_are_read_back(tmp_path):
    u = mg.concave_u(0.12)
    parts = cached_collision_parts(u, tmp_path)
    (entry,) = tmp_path.glob("*.json")
    assert [np.asarray(p) for p in json.loads(entry.read_text())["parts"]] == [pytest.approx(p) for p in parts]
    fake = [[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]]
    entry.write_text(json.dumps({"parts": fake}))  # a rerun reads the entry, computes nothing
    assert [p.tolist() for p in cached_collision_parts(u, tmp_path)] == [[[float(x) for x in r] for r in fake[0]]]
    entry.write_text("{not json")  # damaged: computed again and rewritten
    again = cached_collision_parts(u, tmp_path)
    assert len(again) == len(parts) and all(np.array_equal(x, y) for x, y in zip(again, parts, strict=True))
    assert json.loads(entry.read_text())["parts"] == [p.tolist() for p in parts]


def test_flat_and_messy_meshes_drop_and_rest():
    meshes = [mg.zero_thickness_plane(), mg.non_manifold(), mg.triangle_soup(50), mg.point_parts()]
    Ts = drop_poses(meshes, np.random.default_rng(1), 0.2)
    for m, T in zip(meshes, Ts, strict=True):
        assert np.isfinite(T).all() and trimesh.transform_points(m.vertices, T)[:, 1].min() > 0
    for m in meshes:  # trimesh's resting analysis loops forever on a flat hull or a centre of mass outside it
        Ts, probs = stable_poses(m, dr_recipe().targets.min_pose_probability)
        assert np.isfinite(Ts).all() and probs.sum() == pytest.approx(1.0)


_MEMORY_CHILD = """
import json, resource, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import messy_geometry as mg
from pipeline.planning import physics

mesh = mg.many_components_textured(600, texture_px=2048)  # 600 unwelded cubes, one 12.6 MB texture
physics.collision_parts(mg.box_textured())  # imports warmed up
physics.check_settled([mg.box_textured()] * 2, [np.eye(4)] * 2)
# never more than a few GB whatever happens (the old split copied the texture per piece)
vm = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmSize")][0] * 1024
resource.setrlimit(resource.RLIMIT_AS, (vm + 3 * 2 ** 30, resource.RLIM_INFINITY))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
parts = physics.collision_parts(mesh)
T = np.eye(4)
T2 = T.copy()
T2[0, 3] = 0.05
check = physics.check_settled([mesh, mesh], [T, T2])
grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
print(json.dumps({"parts": len(parts), "grown_kb": grown}))
"""


def test_planning_memory_stays_bounded_on_a_textured_many_component_mesh():
    """Collision parts and the settle check of 600 unwelded textured cubes (3600 pieces
    before welding, 600 after, one 2048² texture): the peak RSS grows by under 200 MB.
    The old per-piece split copied the texture (16.7 MB as RGBA) for each of the 3600
    plates: about 60 GB, a MemoryError under the child's 3 GB address-space cap."""
    tests = Path(__file__).resolve().parent
    proc = subprocess.run([sys.executable, "-c", _MEMORY_CHILD, str(tests)], capture_output=True, text=True,
                          cwd=tests.parent, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["parts"] == MAX_PARTS
    assert out["grown_kb"] < 200 * 1024, out


@pytest.mark.skipif(pybullet_data_path() is None, reason="pybullet_data (test extra) not installed")
def test_heldout_pybullet_meshes():
    root = pybullet_data_path()
    cube = trimesh.load_mesh(root / "cube.obj", process=False)  # 24 vertices, 6 unwelded plates
    (part,) = collision_parts(cube)
    assert np.allclose(np.array(sorted(map(tuple, part))), np.array(sorted(itertools.product((-0.5, 0.5), repeat=3))))
    teddy = trimesh.load_mesh(root / "teddy2_VHACD_CHs.obj", process=False)  # 15 convex hulls (V-HACD)
    parts = collision_parts(teddy)
    pieces = teddy.split(only_watertight=False)
    assert len(parts) == len(pieces) == 15
    assert sorted(ConvexHull(p).volume for p in parts) == pytest.approx(sorted(p.convex_hull.volume for p in pieces))
    duck = trimesh.load_mesh(root / "duck.obj", process=False)  # 10 pieces at UV seams, one solid welded
    assert len(duck.split(only_watertight=False)) == 10 and collision_geometry(duck).n_components == 1
    parts = collision_parts(duck)
    assert 2 <= len(parts) <= MAX_PARTS  # concave: decomposed
    assert sum(ConvexHull(p).volume for p in parts) < ConvexHull(duck.vertices).volume
    samples, _ = trimesh.sample.sample_surface(duck, 2000, seed=0)
    assert _covered(parts, samples, 0.02 * float(np.linalg.norm(np.ptp(duck.vertices, axis=0))))
    lego = trimesh.load_mesh(root / "lego" / "lego.obj", process=False)  # 30 unwelded pieces
    parts = collision_parts(lego)
    assert len(parts) <= MAX_PARTS and _covered(parts, lego.vertices)
