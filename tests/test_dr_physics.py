"""Physics placement: the settle check against analytic layouts (no Blender), and
real drops (Blender rigid bodies in a worker subprocess) whose settled poses pass an
independent mesh test — every object resting on the floor or on another object, none
below the floor, no two interpenetrating — and are cached (re-planning re-simulates
nothing and gives the same specs)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from dr_fixtures import make_dr_catalog

from pipeline.planning.dr import plan_dr
from pipeline.planning.physics import (
    check_settled,
    collision_parts,
    drop_poses,
    penetration_depth,
    surface_gap,
)
from pipeline.spec_geometry import object_mesh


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
    log = plan.metadata["placement"]["scenes"]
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
