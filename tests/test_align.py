"""Category co-alignment (``poseforge align``) on held-out real meshes: members of a
category made from pybullet_data's assets, each stretched, tapered and turned at random
(``heldout_categories.py``), ingested as OBJ files that declare no axes; one member per
category is reviewed (its manual frame set to the truth), the rest aligned. Frames are
judged against the truth each member was made with, modulo the exemplar's symmetry."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from heldout_categories import canonical_base, heldout_item, make_member
from heldout_meshes import pybullet_data_path

from pipeline.assets import align
from pipeline.assets.catalog import Catalog
from pipeline.assets.edits import EditProvenance, apply_edit
from pipeline.cli import main as poseforge
from pipeline.core.frames import make_similarity, similarity_scale
from pipeline.core.symmetry import axis_rotation, parse_symmetry

needs_pybullet = pytest.mark.skipif(pybullet_data_path() is None, reason="needs pybullet (test extra) for pybullet_data")

#: The fast set: category → held-out mesh; 5 members each.
FAST = {"duck": "duck", "mug": "mug", "toy": "lego"}
N_MEMBERS = 5


def test_cube_rotations_are_the_rotation_group_of_the_cube():
    G = align.cube_rotations()
    assert G.shape == (24, 3, 3) and np.allclose(G[0], np.eye(3))
    assert np.allclose(np.einsum("gij,gkj->gik", G, G), np.eye(3)) and np.allclose(np.linalg.det(G), 1.0)
    keys = {g.round().astype(int).tobytes() for g in G}
    assert len(keys) == 24
    assert all((a @ b).round().astype(int).tobytes() in keys for a in G for b in G)  # closed


def test_angle_mod_symmetry():
    R = axis_rotation("x", np.radians(30.0))
    assert align.angle_mod_symmetry(R, np.eye(3), "none") == pytest.approx(30.0, abs=1e-6)
    turn = axis_rotation("y", np.radians(73.0))
    assert align.angle_mod_symmetry(turn, np.eye(3), "y-cone") < 0.7  # 0.02 rad sampling
    assert align.angle_mod_symmetry(turn, np.eye(3), "none") == pytest.approx(73.0, abs=1e-6)
    flip = axis_rotation("y", np.pi)
    assert align.angle_mod_symmetry(flip, np.eye(3), "y-half") < 1e-6
    assert align.angle_mod_symmetry(flip @ R, np.eye(3), "y-half") == pytest.approx(30.0, abs=1e-6)


@needs_pybullet
def test_register_recovers_a_turn_of_a_deformed_duck(tmp_path):
    base = canonical_base(heldout_item("duck"), tmp_path)
    rng = np.random.default_rng(3)
    member = make_member(base, rng)  # stretched, tapered, turned
    # the member in axes a quarter turn and a bit off its true frame
    R_off = axis_rotation("z", np.pi / 2) @ axis_rotation([1.0, 1.0, 0.0], np.radians(12.0))
    shown = trimesh.Trimesh(member.mesh.vertices @ (R_off @ member.R_true).T, member.mesh.faces, process=False)
    reg = align.register(align.ShapeSamples.of_mesh(shown), align.ShapeSamples.of_mesh(base), "none")
    err = align.rotation_angle_deg(reg.R @ R_off)  # R undoes R_off
    assert err < 5.0, err
    assert reg.rival is not None and reg.rival > reg.residual and reg.confidence > 0.5
    # a sphere has no rival pose: every pose is the same one
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    reg = align.register(align.ShapeSamples.of_mesh(ball), align.ShapeSamples.of_mesh(ball), "sphere")
    assert reg.rival is None and reg.residual < align.GOOD_RESIDUAL


# --- the catalog ---------------------------------------------------------------------------
def build_category_catalog(root, sets: dict, n: int, seed: int = 11) -> dict:
    """Member OBJs of each category ingested into ``root``; returns id → (category, R_true, label)."""
    from pipeline.assets.ingest import SourceItem, ingest

    src = root.parent / "src"
    src.mkdir(parents=True, exist_ok=True)
    truth, items = {}, []
    rng = np.random.default_rng(seed)
    for category, name in sets.items():
        item = heldout_item(name)
        base = canonical_base(item, root.parent)
        for k in range(n):
            m = make_member(base, rng)
            path = src / f"{category}_{k}.obj"
            m.mesh.export(path)
            items.append(SourceItem(str(path), category=category))
            truth[path.name] = (category, m.R_true, item.symmetry or "none")
    report = ingest(items, root, workers=1)
    assert not report.failures, report.failures
    return {r.id: truth[r.source_path.rsplit("/", 1)[-1]] for r in Catalog.load(root)}


def rotation_of(record) -> np.ndarray:
    return record.T[:3, :3] / similarity_scale(record.T)


def review_to_truth(root, rid, R_true, label):
    """A person sets the record's frame to the truth (and its label): pose manual."""
    rec = Catalog.load(root).get(rid)
    delta = R_true @ rotation_of(rec).T
    return apply_edit(root, rid, make_similarity(delta), symmetry=label, confirm_pose=True,
                      provenance=EditProvenance(request={"delta": make_similarity(delta).tolist()}))


@pytest.fixture(scope="module")
def fast_catalog(tmp_path_factory):
    if pybullet_data_path() is None:
        pytest.skip("needs pybullet (test extra) for pybullet_data")
    root = tmp_path_factory.mktemp("align") / "catalog"
    truth = build_category_catalog(root, FAST, N_MEMBERS)
    exemplars = {}
    for rid, (category, R_true, label) in truth.items():
        if category not in exemplars:
            exemplars[category] = rid
            review_to_truth(root, rid, R_true, label)
    return root, truth, exemplars


@needs_pybullet
def test_align_fast_set_meets_the_bar(fast_catalog, tmp_path, capsys):
    """≥ 90 % of the non-exemplar members within 10° of the truth (mod the exemplar's
    symmetry); provenance, exemplar, residual and confidence recorded; the failures (if
    any) carry the lowest confidence."""
    import shutil

    root = tmp_path / "catalog"
    shutil.copytree(fast_catalog[0], root)
    truth, exemplars = fast_catalog[1], fast_catalog[2]
    ex_bytes = {rid: (root / "models" / rid / "model.ply").read_bytes() for rid in exemplars.values()}
    assert poseforge(["align", "--catalog", str(root)]) == 0
    assert "aligned" in capsys.readouterr().out
    cat = Catalog.load(root)
    rows = []
    for rid, (category, R_true, label) in truth.items():
        rec = cat.get(rid)
        if rid in exemplars.values():
            assert rec.provenance["pose"] == "manual"  # never overwritten
            assert (root / "models" / rid / "model.ply").read_bytes() == ex_bytes[rid]
            continue
        o = rec.orientation
        assert rec.provenance["pose"] == "aligned" and rec.provenance["symmetry"] == "aligned"
        assert o["up_source"] == "aligned" and o["exemplar"] == exemplars[category]
        assert rec.symmetry == parse_symmetry(label).name
        assert 0.0 <= o["up_confidence"] <= 1.0 and o["residual"] > 0.0
        assert rec.edits[-1]["align"]["exemplar"] == exemplars[category]
        err = align.angle_mod_symmetry(rotation_of(rec), R_true, label)
        rows.append((category, rid, err, o["residual"], o["up_confidence"]))
    good = [r for r in rows if r[2] < 10.0]
    print("\nalign fast set: " + ", ".join(f"{c} {e:.1f} deg (res {r:.3f}, conf {k:.2f})" for c, _, e, r, k in rows))
    assert len(good) >= 0.9 * len(rows), rows
    bad = [r for r in rows if r[2] >= 10.0]
    for r in bad:  # a failure is flagged: low confidence and a warning
        assert r[4] < align.LOW_CONFIDENCE
        assert any(str(w).startswith(align.ALIGN_WARNING) for w in cat.get(r[1]).warnings)
    # the models files follow: the aligned model's up is the exemplar's up
    models_info = json.loads((root / "models_info.json").read_text())
    for rid in truth:
        rec = cat.get(rid)
        assert models_info[str(rec.obj_id)]["size_y"] == pytest.approx(rec.size[1] * 1000.0)


@needs_pybullet
def test_rerun_is_idempotent_and_follows_a_changed_exemplar(fast_catalog, tmp_path):
    import shutil

    root = tmp_path / "catalog"
    shutil.copytree(fast_catalog[0], root)
    truth, exemplars = fast_catalog[1], fast_catalog[2]
    ex = exemplars["duck"]
    ducks = [rid for rid, t in truth.items() if t[0] == "duck"]
    two = [rid for rid in ducks if rid != ex][:2]
    first = align.align_catalog(root, category="duck", ids=two + [ex])
    assert first.count("aligned") == 2 and first.count("reviewed") == 1
    before = (root / "catalog.json").read_bytes()
    again = align.align_catalog(root, category="duck", ids=two)
    assert again.count("kept") == 2 and again.count("aligned") == 0
    assert (root / "catalog.json").read_bytes() == before  # nothing rewritten
    # the reviewer turns the duck exemplar's frame a quarter about up: the members follow
    apply_edit(root, ex, make_similarity(axis_rotation("y", np.pi / 2).round()),
               provenance=EditProvenance(request={"rotate": ["y:90"]}))
    third = align.align_catalog(root, category="duck", ids=two)
    assert third.count("aligned") == 2
    cat = Catalog.load(root)
    Ry = axis_rotation("y", np.pi / 2)
    for rid in two:
        _, R_true, label = truth[rid]
        assert align.angle_mod_symmetry(rotation_of(cat.get(rid)), Ry @ R_true, label) < 10.0
    assert align.align_catalog(root, ids=two[:1], force=True).count("aligned") == 1
    # --category leaves the other categories alone: nothing to do for a mug among duck ids
    mug = next(rid for rid, t in truth.items() if t[0] == "mug" and rid != exemplars["mug"])
    assert align.align_catalog(root, category="duck", ids=[mug]).results == []
    assert Catalog.load(root).get(mug).provenance["pose"] == "auto"


@needs_pybullet
def test_one_broken_model_does_not_stop_the_run(fast_catalog, tmp_path):
    import shutil

    root = tmp_path / "catalog"
    shutil.copytree(fast_catalog[0], root)
    truth, exemplars = fast_catalog[1], fast_catalog[2]
    members = [rid for rid, t in truth.items() if t[0] == "toy" and rid != exemplars["toy"]]
    (root / "models" / members[0] / "model.glb").write_bytes(b"broken")
    report = align.align_catalog(root, category="toy", ids=members[:2])
    by_id = {r.record_id: r for r in report.results}
    assert by_id[members[0]].status == "failed" and "model.glb" in by_id[members[0]].reason
    assert by_id[members[1]].status == "aligned"  # the next one goes on
    assert Catalog.load(root).get(members[0]).provenance["pose"] == "auto"  # nothing half-written
    # no exemplar in a category: nothing to do, said so
    assert align.align_catalog(root, ids=[members[0]]).results[0].status == "failed"
    cat = Catalog.load(root)
    cat.get(members[1]).category = "nothing-reviewed"
    cat.save()
    assert align.align_catalog(root, ids=[members[1]]).results[0].status == "no-exemplar"


@needs_pybullet
def test_ingest_align_applies_it_when_exemplars_exist(fast_catalog, tmp_path):
    """New members of a reviewed category, ingested with ``--align``, come in aligned."""
    import shutil

    root = tmp_path / "catalog"
    shutil.copytree(fast_catalog[0], root)
    truth, exemplars = fast_catalog[1], fast_catalog[2]
    base = canonical_base(heldout_item("mug"), tmp_path)
    rng = np.random.default_rng(99)
    new = {}
    src = tmp_path / "new"
    src.mkdir()
    for k in range(2):
        m = make_member(base, rng)
        m.mesh.export(src / f"mug_new_{k}.obj")
        new[f"mug_new_{k}.obj"] = m.R_true
    (src / "cats.json").write_text(json.dumps({f"mug_new_{k}": "mug" for k in range(2)}))
    assert poseforge(["ingest", str(src), "--catalog", str(root), "--categories", str(src / "cats.json"),
                      "--workers", "1", "-q", "--align"]) == 0
    cat = Catalog.load(root)
    got = [r for r in cat if r.source_path.rsplit("/", 1)[-1] in new]
    assert len(got) == 2
    for rec in got:
        assert rec.provenance["pose"] == "aligned" and rec.orientation["exemplar"] == exemplars["mug"]
        assert align.angle_mod_symmetry(rotation_of(rec), new[rec.source_path.rsplit("/", 1)[-1]], "none") < 10.0
    # the members ingested before were not part of this ingest: left as they were
    assert all(cat.get(rid).provenance["pose"] == "auto" for rid, t in truth.items()
               if t[0] == "mug" and rid != exemplars["mug"])
