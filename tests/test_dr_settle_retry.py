"""DR physics placement when the drop does not settle: re-drops from new start poses over
the same drop disc, then the ``separated`` fallback (``placement.retries``).

The simulator is replaced by a scripted one (``pipeline.planning.dr.settle``): it
answers each drop request either with the start poses (objects hanging in the air, which
the real mesh check rejects) or with the objects lowered onto the floor apart from each
other (which it accepts). What is checked is the planner's own work on those answers:
how many rounds, which start poses each re-drop gets, what the log says, and that the
specs hold poses the mesh check (:func:`pipeline.planning.physics.check_settled`)
accepts. The real Blender drop is tested in ``test_dr_physics.py``.
"""
from __future__ import annotations

import numpy as np
import trimesh

from pipeline.assets.catalog import Catalog, CatalogRecord
from pipeline.geometry.spec_geometry import object_mesh
from pipeline.planning import dr
from pipeline.planning.physics import SettleResult, check_settled
from pipeline.planning.placement import footprint

N_TARGETS = 4  # the original and variants.n = 3
STICK = (0.02, 0.3, 0.02)  # tall and thin: it lies down, so its resting footprint is ~10x its upright one


def _stick_catalog(root) -> Catalog:
    cat = Catalog(root)
    mesh = trimesh.creation.box(extents=STICK)
    d = cat.model_dir("stick")
    d.mkdir(parents=True, exist_ok=True)
    cat.glb_path("stick").write_bytes(trimesh.Scene(mesh).export(file_type="glb"))
    mm = mesh.copy()
    mm.apply_scale(1000.0)
    mm.export(cat.ply_path("stick"))
    cat.records["stick"] = CatalogRecord(
        id="stick", obj_id=1, source_path="/src/stick.glb", source_sha256=f"{1:064x}", T_canonical=np.eye(4).tolist(),
        size=list(STICK), diameter=float(np.linalg.norm(STICK)), symmetry="box", category="stick")
    cat.save()
    return cat


def _on_the_floor(request: dict) -> dict:
    """Each object of a drop request, turned as it started, lowered onto the floor: the
    targets (the first ``N_TARGETS``) on a 2 x 2 grid, the distractors in a row 5 m away."""
    out = {}
    pts = [np.concatenate([np.asarray(p, dtype=np.float64) for p in o["parts"]]) for o in request["objects"]]
    rot = [np.asarray(o["T_start"], dtype=np.float64)[:3, :3] for o in request["objects"]]
    world = [p @ R.T for p, R in zip(pts, rot, strict=True)]
    radius = max(float(np.linalg.norm(w - (w.min(0) + w.max(0)) / 2, axis=1).max()) for w in world)
    step = 2.0 * radius + 0.02
    for k, (o, w, R) in enumerate(zip(request["objects"], world, rot, strict=True)):
        x, z = ((k % 2) * step, (k // 2) * step) if k < N_TARGETS else (5.0 + k * step, 0.0)
        c = (w.min(0) + w.max(0)) / 2
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = (x - c[0], -w[:, 1].min(), z - c[2])
        out[str(o["id"])] = T.tolist()
    return out


class ScriptedSettle:
    """Answers round ``r`` (one call per round) with the start poses (not resting) while
    ``r < good_from``, then with :func:`_on_the_floor`; keeps every request it got."""

    def __init__(self, good_from: int):
        self.good_from, self.rounds = good_from, []

    def __call__(self, requests, cache_dir, settings=None, blender=None, timeout_s=1800.0):
        self.rounds.append([{o["id"]: np.array(o["T_start"]) for o in r["objects"]} for r in requests])
        good = len(self.rounds) > self.good_from
        return [SettleResult(r["key"], _on_the_floor(r) if good else {str(o["id"]): o["T_start"] for o in r["objects"]},
                             {str(o["id"]): 0.0 for o in r["objects"]}, 0.01) for r in requests]


def _plan(tmp_path, monkeypatch, settle, retries: int, scenes: int):
    monkeypatch.setattr(dr, "settle", settle)
    overrides = {"scenes_per_object": scenes, "views.n_views": 1, "camera.resolution": [48, 36], "variants.pool": 3,
                 "variants.n": N_TARGETS - 1, "variants.texture_size": 32, "distractors.n": 2,
                 "placement.mode": "physics", "placement.retries": retries}
    return dr.plan_dr(_stick_catalog(tmp_path / "catalog"), tmp_path / "ds" / "models_textured", overrides=overrides,
                      state_dir=tmp_path / "state")


def _scene_objects(plan, scene_id):
    spec = next(s for s in plan.specs if s.frame["scene_id"] == scene_id)
    objs = [o for o in spec.objects if o.instance_id not in spec.frame["tags"]["wall_instance_ids"]]
    return spec, objs, [object_mesh(o) for o in objs], [np.asarray(o.T_world_object) for o in objs]


def _target_xz_radius(round_requests) -> np.ndarray:
    """Horizontal distance (m) of each target's start from the drop axis (the stick's
    bounding-sphere centre is its origin)."""
    return np.array([np.hypot(T[0, 3], T[2, 3]) for scene in round_requests for i, T in scene.items() if i <= N_TARGETS])


def test_a_failed_drop_is_dropped_again_over_the_same_disc(tmp_path, monkeypatch):
    settle = ScriptedSettle(good_from=1)
    plan = _plan(tmp_path, monkeypatch, settle, retries=2, scenes=8)
    assert len(settle.rounds) == 2  # the first drop of every scene failed, the re-drop passed
    first, again = settle.rounds
    for before, after in zip(first, again, strict=True):  # new start poses for every object
        assert before.keys() == after.keys()
        assert all(not np.allclose(before[i], after[i]) for i in before)
    # the re-drop uses the first drop's disc, from the resting footprints: the stick lies
    # down, so a disc from its upright footprint would be ~10x smaller
    upright = footprint(trimesh.creation.box(extents=STICK), np.eye(4)).radius
    assert upright < 0.015
    r_first, r_again = _target_xz_radius(first), _target_xz_radius(again)
    assert len(r_first) == len(r_again) == 8 * N_TARGETS
    assert 0.7 < r_again.mean() / r_first.mean() < 1.4, (r_first.mean(), r_again.mean())
    assert r_again.max() > 1.6 * np.sqrt(N_TARGETS) * upright * 3
    log = plan.metadata.placement.scenes
    assert [e["attempts"] for e in log] == [2] * 8 and all(e["ok"] and "fallback" not in e for e in log)
    for e in log:  # the failed round is kept: every object hung in the air
        (failed,) = e["failed_attempts"]
        assert failed["not_resting"] == list(range(1, N_TARGETS + 3))
    for scene_id in range(1, 9):
        spec, objs, meshes, Ts = _scene_objects(plan, scene_id)
        assert spec.frame["tags"]["placement"] == "physics"
        assert check_settled(meshes, Ts).ok
        expected = _on_the_floor({"objects": [{"id": o.instance_id, "T_start": settle.rounds[1][scene_id - 1][o.instance_id],
                                               "parts": [np.asarray(m.vertices)]} for o, m in zip(objs, meshes, strict=True)]})
        for o, T in zip(objs, Ts, strict=True):  # the settled poses reach the specs
            np.testing.assert_allclose(T, expected[str(o.instance_id)], atol=1e-5)


def test_a_drop_that_never_settles_falls_back_to_separated(tmp_path, monkeypatch):
    settle = ScriptedSettle(good_from=99)
    plan = _plan(tmp_path, monkeypatch, settle, retries=2, scenes=2)
    assert len(settle.rounds) == 3  # the drop and two re-drops
    for s in range(2):  # each round started from other poses
        starts = [r[s] for r in settle.rounds]
        for a in range(3):
            for b in range(a + 1, 3):
                assert all(not np.allclose(starts[a][i], starts[b][i]) for i in starts[a])
    log = plan.metadata.placement.scenes
    assert [e["fallback"] for e in log] == ["separated", "separated"]
    assert all(not e["ok"] and e["attempts"] == 3 and len(e["failed_attempts"]) == 3 for e in log)
    for scene_id in (1, 2):
        spec, objs, meshes, Ts = _scene_objects(plan, scene_id)
        assert spec.frame["tags"]["placement"] == "separated-fallback"
        check = check_settled(meshes, Ts)
        assert check.ok and check.max_penetration_m == 0.0
        assert all(o.on == "floor" for o in check.objects)  # separated: nothing rests on another


def test_no_retries_means_one_drop(tmp_path, monkeypatch):
    settle = ScriptedSettle(good_from=99)
    plan = _plan(tmp_path, monkeypatch, settle, retries=0, scenes=1)
    assert len(settle.rounds) == 1
    (entry,) = plan.metadata.placement.scenes
    assert entry["attempts"] == 1 and entry["fallback"] == "separated"
