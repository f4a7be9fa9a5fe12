"""Review-session logic (pipeline/review.py), headless: filters, progress, pending edits,
saving through annotate_record, on-disk change detection, overlay geometry."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from pipeline import review
from pipeline.assets.catalog import Catalog, CatalogRecord
from pipeline.assets.export import extents_and_diameter, read_ply_mm, write_model_files
from pipeline.core.frames import gltf_to_blender_points, similarity_scale
from pipeline.core.symmetry import axis_rotation

#: id → (mesh builder, category, symmetry, provenance, warnings)
SAMPLE_MODELS = {
    "box-a": (lambda: trimesh.creation.box(extents=(0.2, 0.1, 0.05)), "box", "box", "auto", ["missing-texture: lid.png"]),
    "can-b": (lambda: trimesh.creation.cylinder(radius=0.033, height=0.12, sections=32).apply_transform(
        trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])), "can", "y-cylinder", "manual", []),
    "mug-c": (lambda: trimesh.util.concatenate([
        trimesh.creation.box(extents=(0.08, 0.1, 0.08)),
        trimesh.creation.box(extents=(0.03, 0.05, 0.01)).apply_translation((0.055, 0.0, 0.0))]),
        "mug", "none", "auto", ["near-tie: forward"]),
}


def build_catalog(root, ids=tuple(SAMPLE_MODELS)) -> Catalog:
    """A small catalog written the way ingest writes one (canonical models, identity
    T_canonical, box-centred), without running the proposal."""
    catalog = Catalog(root)
    for obj_id, rid in enumerate(ids, start=1):
        build, category, symmetry, prov, warnings = SAMPLE_MODELS[rid]
        mesh = build()
        centre = (mesh.bounds[0] + mesh.bounds[1]) / 2.0
        mesh.apply_translation(-centre)
        files = write_model_files(catalog.model_dir(rid), [mesh])
        extents, diameter = extents_and_diameter(mesh.vertices)
        catalog.records[rid] = CatalogRecord(
            id=rid, obj_id=obj_id, source_path=f"/src/{rid}.glb", source_sha256=f"{obj_id:064x}",
            T_canonical=np.eye(4).tolist(), size=[float(v) for v in extents], diameter=float(diameter),
            symmetry=symmetry, category=category, provenance={"pose": prov, "symmetry": prov, "scale": "auto"},
            warnings=list(warnings), files=files)
    catalog.save()
    return catalog


@pytest.fixture
def catalog(tmp_path):
    return build_catalog(tmp_path / "cat")


def ply_points_m(catalog_root, rid):
    v, _ = read_ply_mm(Catalog(catalog_root).ply_path(rid))
    return v / 1000.0


# --- filters and progress -------------------------------------------------------------
def test_filters_and_progress(catalog):
    records = list(catalog)
    assert review.progress(records) == review.Progress(reviewed=1, total=3, in_filter=3, reviewed_in_filter=1)
    unreviewed = review.RecordFilter(unreviewed=True)
    assert [r.id for r in records if unreviewed.matches(r)] == ["box-a", "mug-c"]
    assert [r.id for r in records if review.RecordFilter(category="MUG").matches(r)] == ["mug-c"]
    assert [r.id for r in records if review.RecordFilter(warning="missing-texture").matches(r)] == ["box-a"]
    assert [r.id for r in records if review.RecordFilter(warning="*").matches(r)] == ["box-a", "mug-c"]
    assert [r.id for r in records if review.RecordFilter(unreviewed=True, warning="tie").matches(r)] == ["mug-c"]
    assert review.categories(records) == ["box", "can", "mug"]
    assert review.warning_kinds(records) == ["missing-texture", "near-tie"]
    p = review.progress(records, unreviewed)
    assert (p.in_filter, p.reviewed_in_filter) == (2, 0)


def test_walk_keeps_pending_edits_and_order(catalog):
    session = review.ReviewSession(catalog.root, review.RecordFilter(unreviewed=True))
    assert session.order == ["box-a", "mug-c"] and session.current_id == "box-a"
    session.update("box-a", lambda e: setattr(e, "symmetry", "y-half"))
    assert session.step(1) == "mug-c"
    assert session.step(1) == "mug-c"  # clamped at the end
    assert session.step(-5) == "box-a"
    assert session.is_dirty("box-a") and not session.is_dirty("mug-c")
    assert session.pending["box-a"].symmetry == "y-half"  # kept across next / previous
    assert session.dirty_ids() == ["box-a"]
    assert session.position() == (1, 2)
    session.set_filter(review.RecordFilter(category="mug"))
    assert session.order == ["mug-c"] and session.current_id == "mug-c"
    session.goto("can-b")  # outside the filter: still reachable
    assert session.current_id == "can-b"


# --- pure frame edits -------------------------------------------------------------------
def test_quarter_turns_are_exact():
    delta = np.eye(4)
    for _ in range(4):
        delta = review.rotate_delta(delta, "z", 90.0)
    assert np.array_equal(delta, np.eye(4))
    R = review.rotate_delta(np.eye(4), "z", 90.0)[:3, :3]
    assert np.array_equal(R @ [1.0, 0, 0], [0.0, 1.0, 0.0])  # right-handed: x → y about z
    flipped = review.flip_forward_delta(np.eye(4))
    assert np.array_equal(flipped[:3, :3] @ [1.0, 0, 0], [-1.0, 0, 0])
    free = review.rotate_delta(np.eye(4), "x", 30.0)
    assert np.allclose(free[:3, :3], axis_rotation("x", np.radians(30)))


def test_recentre_and_rescale():
    pts = trimesh.creation.box(extents=(0.2, 0.1, 0.05)).vertices + [0.03, -0.01, 0.0]
    delta = review.recentre_delta(np.eye(4), pts)
    centre, extents = review.box_of(review.apply_delta(delta, pts))
    assert np.allclose(centre, 0, atol=1e-12) and np.allclose(extents, [0.2, 0.1, 0.05])
    delta, factor = review.rescale_delta(np.eye(4), pts, 0.5, "max")
    centre, extents = review.box_of(review.apply_delta(delta, pts))
    assert factor == pytest.approx(2.5) and np.allclose(extents, [0.5, 0.25, 0.125]) and np.allclose(centre, 0, atol=1e-12)
    delta, _ = review.rescale_delta(np.eye(4), pts, 0.3, "height")
    assert review.box_of(review.apply_delta(delta, pts))[1][1] == pytest.approx(0.3)
    delta, _ = review.rescale_delta(np.eye(4), pts, 1.0, "diagonal")
    assert np.linalg.norm(review.box_of(review.apply_delta(delta, pts))[1]) == pytest.approx(1.0)
    assert similarity_scale(delta) == pytest.approx(1.0 / np.linalg.norm([0.2, 0.1, 0.05]))
    with pytest.raises(ValueError):
        review.rescale_delta(np.eye(4), pts, -1.0)


def test_pending_edit_symmetry_follows_quarter_rotations(catalog):
    can = catalog.get("can-b")
    edit = review.PendingEdit(delta=review.rotate_delta(np.eye(4), "x", 90.0))
    assert edit.symmetry_new(can) == "z-cylinder"  # the can's axis y went to z
    assert any("y-cylinder → z-cylinder" in line for line in edit.describe(can))
    assert review.PendingEdit(delta=review.rotate_delta(np.eye(4), "x", 30.0)).symmetry_new(can) is None
    # a label set by the user is carried along rotations made after it
    edit = review.PendingEdit()
    edit.set_symmetry("y-quarter")
    edit.delta = review.rotate_delta(edit.delta, "x", 90.0)
    assert edit.symmetry_new(can) == "z-quarter"
    edit.set_symmetry("y-half")  # set again in the rotated frame: taken as is
    assert edit.symmetry_new(can) == "y-half"
    edit.delta = review.rotate_delta(edit.delta, "y", 90.0)  # about its own axis: unchanged
    assert edit.symmetry_new(can) == "y-half"
    mirrored = review.PendingEdit(delta=np.diag([-1.0, 1, 1, 1]))
    with pytest.raises(ValueError, match="mirrored"):
        mirrored.rotation()
    assert any("cannot be saved" in line for line in mirrored.describe(can))


def test_apply_arguments_pass_the_delta_itself(catalog):
    """The save hands the pending delta to apply_edit unchanged (no up/forward/size
    re-derived from it); the edits log states the steps in annotate's vocabulary."""
    box = catalog.get("box-a")
    edit = review.PendingEdit()
    edit.rotate("z", 90.0)
    edit.rotate("x", -90.0)
    args = review.apply_arguments(box, edit)
    assert args.delta is edit.delta and args.confirm_pose is True
    assert args.symmetry == "box" and args.provenance.scale is None
    assert args.provenance.request == {"rotate": ["z:90", "x:-90"], "symmetry": "box"}
    assert np.array_equal(edit.steps_rotation(), args.delta[:3, :3])
    # a free-hand turn (float32 in Blender) is saved as the matrix it is, not snapped
    turned = args.delta.copy()
    turned[0, 1] += 1e-7
    free = review.PendingEdit(delta=turned, steps=list(edit.steps))
    free_args = review.apply_arguments(box, free)
    assert free_args.provenance.request["delta"] == free.delta.tolist()
    # a typed size: the exact factor and the size as stated
    points = ply_points_m(catalog.root, "box-a")
    sized = review.PendingEdit()
    k = sized.rescale(points, 0.4, "max")
    sized_args = review.apply_arguments(box, sized)
    assert k == pytest.approx(2.0) and sized_args.provenance.scale.metres_per_unit == k * similarity_scale(box.T)
    assert sized_args.provenance.request == {"symmetry": "box", "size": 0.4}
    assert sized_args.provenance.scale.entry() == {"factor": k, "method": "manual-size", "size_m": 0.4}
    # scaled by hand in the viewport afterwards: a factor, not the stale size
    sized.delta = np.diag([3.0, 3.0, 3.0, 1.0])
    hand = review.apply_arguments(box, sized).provenance
    assert hand.scale.method == "manual-factor" and hand.request["scale"] == pytest.approx(3.0)
    # ... and a typed size after that free-hand scale is a size again, its factor the delta's
    sized.rescale(points, 0.5, "max")
    again = review.apply_arguments(box, sized).provenance
    assert again.scale.method == "manual-size" and again.request["size"] == 0.5
    assert again.scale.metres_per_unit == pytest.approx(similarity_scale(sized.delta) * similarity_scale(box.T), rel=1e-12)


# --- saving through annotate_record ---------------------------------------------------
def test_save_rotation_moves_ply_and_record(catalog):
    root = catalog.root
    before = ply_points_m(root, "box-a")
    T_before = catalog.get("box-a").T
    session = review.ReviewSession(root)
    session.mark_loaded("box-a")
    session.update("box-a", lambda e: setattr(e, "delta", review.rotate_delta(e.delta, "z", 90.0)))
    saved = session.save("box-a")
    Rz = review.quarter_turn("z", 1)
    Rz4 = np.eye(4)
    Rz4[:3, :3] = Rz
    rec = Catalog.load(root).get("box-a")
    assert np.allclose(rec.T, Rz4 @ T_before, atol=1e-9)
    assert np.allclose(ply_points_m(root, "box-a"), before @ Rz.T, atol=1e-6)  # same vertex order, rotated
    assert np.allclose(rec.size, [0.1, 0.2, 0.05], atol=1e-6)
    assert rec.provenance["pose"] == "manual" and rec.provenance["symmetry"] == "manual"
    assert saved.id == "box-a" and not session.is_dirty("box-a")
    assert session.progress().reviewed == 2


def test_save_symmetry_writes_bop_symmetries(catalog):
    root = catalog.root
    session = review.ReviewSession(root)
    session.goto("mug-c")
    session.mark_loaded("mug-c")
    session.update("mug-c", lambda e: setattr(e, "symmetry", "y-quarter"))
    session.save("mug-c")
    info = json.loads((root / "models_info.json").read_text())["3"]
    got = np.array(info["symmetries_discrete"]).reshape(-1, 4, 4)
    want = [np.rint(axis_rotation("y", k * np.pi / 2)) for k in (1, 2, 3)]
    assert len(got) == 3 and "symmetries_continuous" not in info
    for W in want:
        assert any(np.allclose(G[:3, :3], W, atol=1e-9) and np.allclose(G[:3, 3], 0) for G in got)
    assert Catalog.load(root).get("mug-c").symmetry == "y-quarter"


def test_accept_marks_reviewed_without_moving(catalog):
    root = catalog.root
    before = (root / "models/mug-c/model.ply").read_bytes()
    session = review.ReviewSession(root)
    session.goto("mug-c")
    session.mark_loaded("mug-c")
    session.update("mug-c", lambda e: setattr(e, "accepted", True))
    assert session.is_dirty("mug-c")
    session.save("mug-c")
    rec = Catalog.load(root).get("mug-c")
    assert review.is_reviewed(rec) and rec.symmetry == "none"
    assert rec.provenance["pose"] == "manual" and rec.provenance["symmetry"] == "manual"  # both confirmed
    assert np.allclose(rec.T, np.eye(4), atol=1e-12)
    v_old = read_ply_from_bytes(before)
    assert np.allclose(ply_points_m(root, "mug-c"), v_old, atol=1e-7)


def read_ply_from_bytes(data: bytes) -> np.ndarray:
    import io

    mesh = trimesh.load(io.BytesIO(data), file_type="ply", process=False, force="mesh")
    return np.asarray(mesh.vertices) / 1000.0


def test_refuses_to_overwrite_changed_model(catalog):
    root = catalog.root
    session = review.ReviewSession(root)
    session.mark_loaded("box-a")
    session.update("box-a", lambda e: setattr(e, "symmetry", "y-half"))
    # someone else annotates the same model meanwhile (a second Blender, the CLI)
    from pipeline.assets.edits import annotate_record

    annotate_record(root, "box-a", rotate=["y:90"])
    ply_after_other = (root / "models/box-a/model.ply").read_bytes()
    assert session.changed_on_disk("box-a") == ["catalog.json", "model.glb", "model.ply"]
    with pytest.raises(review.ChangedOnDiskError, match="changed on disk"):
        session.save("box-a")
    assert (root / "models/box-a/model.ply").read_bytes() == ply_after_other  # nothing written
    assert session.is_dirty("box-a")  # the edit is kept
    session.save("box-a", force=True)
    assert Catalog.load(root).get("box-a").symmetry == "y-half"
    assert session.changed_on_disk("box-a") == []


def test_change_elsewhere_in_catalog_does_not_block(catalog):
    root = catalog.root
    session = review.ReviewSession(root)
    session.mark_loaded("box-a")
    from pipeline.assets.edits import annotate_record

    annotate_record(root, "mug-c", symmetry="y-half")  # another record changes catalog.json
    assert session.changed_on_disk("box-a") == []


def test_reload_drops_edit_and_takes_disk_state(catalog):
    root = catalog.root
    session = review.ReviewSession(root)
    session.mark_loaded("box-a")
    session.update("box-a", lambda e: setattr(e, "symmetry", "cube"))
    (root / "models/box-a/model.glb").write_bytes((root / "models/box-a/model.glb").read_bytes() + b"\0")
    assert session.changed_on_disk("box-a") == ["model.glb"]
    session.reload("box-a")
    assert not session.is_dirty("box-a") and session.changed_on_disk("box-a") == []


def test_session_roundtrip_keeps_pending(catalog):
    session = review.ReviewSession(catalog.root, review.RecordFilter(unreviewed=True))
    session.mark_loaded("mug-c")
    session.goto("mug-c")
    session.update("mug-c", lambda e: setattr(e, "delta", review.rotate_delta(e.delta, "y", -90.0)))
    data = json.loads(json.dumps(session.to_dict()))
    back = review.ReviewSession.from_dict(data)
    assert back.current_id == "mug-c" and back.filter == session.filter
    assert np.array_equal(back.pending["mug-c"].delta, session.pending["mug-c"].delta)
    assert back.loaded["mug-c"] == session.loaded["mug-c"]


# --- overlay geometry -------------------------------------------------------------------
def test_overlay_geometry_in_blender_axes():
    extents = np.array([0.2, 0.1, 0.05])
    g = review.overlay_geometry(extents, "y-cone")
    # canonical up (+y) is Blender +z; forward +x stays +x
    assert np.allclose(g.segments["axis_y"][0], [[0, 0, 0], [0, 0, 0.18]])
    assert np.allclose(g.segments["axis_x"][0], [[0, 0, 0], [0.18, 0, 0]])
    assert np.allclose(g.segments["axis_z"][0][1], [0, -0.18, 0])
    box = g.segments["bbox"].reshape(-1, 3)
    assert g.segments["bbox"].shape == (12, 2, 3)
    assert np.allclose(box.min(0), [-0.1, -0.025, -0.05]) and np.allclose(box.max(0), [0.1, 0.025, 0.05])
    lengths = np.linalg.norm(g.segments["bbox"][:, 1] - g.segments["bbox"][:, 0], axis=1)
    assert sorted(np.round(lengths, 6)) == sorted([0.2] * 4 + [0.1] * 4 + [0.05] * 4)
    texts = [t for _, _, t in g.labels]
    assert "+x forward" in texts and "+y up" in texts and "0.200 × 0.100 × 0.050 m (x × y × z)" in texts
    assert "C∞ about y" in texts


def _glyph_vertex_count(g):
    """Points of the symmetry layer that are off the axis line (i.e. glyph points)."""
    seg = g.segments["symmetry"]
    return int(np.sum(np.linalg.norm(seg[:, 0, :2], axis=1) > 1e-9))


def test_symmetry_glyphs_per_order():
    ext = np.array([0.1, 0.2, 0.1])
    none = review.overlay_geometry(ext, "none")
    assert "symmetry" not in none.segments and ("no symmetry" in [t for _, _, t in none.labels])
    half, quarter, cont = (review.overlay_geometry(ext, s) for s in ("y-half", "y-quarter", "y-cone"))
    # the y axis (Blender z) is dashed: 8 dashes; glyph at the top end of the axis
    for g in (half, quarter, cont):
        seg = g.segments["symmetry"]
        on_axis = np.all(np.abs(seg[:, :, :2]) < 1e-12, axis=(1, 2))
        assert on_axis.sum() == 8
        glyph = seg[~on_axis]
        assert np.allclose(glyph[:, :, 2], 0.1 + 0.25 * 0.2)  # in the plane ⟂ the axis at its tip
    assert len(quarter.segments["symmetry"]) - 8 == 4  # a square
    r_half = np.linalg.norm(half.segments["symmetry"][8:, 0, :2], axis=1)
    r_cont = np.linalg.norm(cont.segments["symmetry"][8:, 0, :2], axis=1)
    assert np.ptp(r_cont) < 1e-12 and np.ptp(r_half) > 0.3 * r_half.max()  # circle vs ellipse
    labels = {s: [t for _, _, t in review.overlay_geometry(ext, s).labels if t.startswith("C")] for s in ("y-half", "y-quarter", "box", "sphere")}
    assert labels["y-half"] == ["C2 about y"] and labels["y-quarter"] == ["C4 about y"]
    assert labels["box"] == ["C2 about x", "C2 about y", "C2 about z"]
    assert labels["sphere"] == ["C∞ about x", "C∞ about y", "C∞ about z"]


def test_ring_preview_is_the_planned_ring(catalog):
    """The preview shows the views `render benchmark` renders for a record: the planner's
    own specs (a template with 3 views, one visibility level) put their cameras exactly
    where the preview's are; another object id gives another ring."""
    from pipeline.planning.benchmark import benchmark_recipe, load_template, plan_object
    from pipeline.planning.recipe import apply_overrides

    tpl = apply_overrides(load_template(), {"views.n_views": 3, "views.n_candidates": 60, "visibility.levels": [1.0]})
    rec = catalog.get("mug-c")
    specs, _, _, _ = plan_object(catalog, rec, benchmark_recipe(tpl), 1)
    preview = review.ring_preview(rec.size, rec.diameter, rec.obj_id, template=tpl)
    assert len(specs) == len(preview["T_object_cam"]) == 3
    T_world_obj = np.asarray(specs[0].objects[0].T_world_object)
    for spec, T_obj_cam in zip(specs, preview["T_object_cam"]):
        assert np.array_equal(np.asarray(spec.camera.T_world_cam), T_world_obj @ T_obj_cam)
        assert spec.frame["tags"]["candidate_index"] in preview["kept_indices"]
    assert [s.frame["tags"]["candidate_index"] for s in specs] == list(preview["kept_indices"])
    other = review.ring_preview(rec.size, rec.diameter, rec.obj_id + 1, template=tpl)
    assert not np.array_equal(other["kept_indices"], preview["kept_indices"])
    # the shipped template is the default: 20 of 500 candidates
    default = review.ring_preview(rec.size, rec.diameter, rec.obj_id)
    assert default["T_object_cam"].shape == (20, 4, 4) and default["positions"].shape == (500, 3)


def test_ring_preview_without_the_planner_says_why(monkeypatch):
    """In a Blender without PyYAML the planner does not import: the preview raises a
    clear error (the UI draws no ring and says why) instead of using a copy of the recipe."""
    import sys

    monkeypatch.setitem(sys.modules, "pipeline.planning.benchmark", None)  # import fails
    with pytest.raises(review.RingUnavailable, match="PyYAML"):
        review.ring_preview(np.array([0.1, 0.2, 0.1]), 0.25, 1)


def test_camera_ring_preview():
    extents = np.array([0.12, 0.2, 0.12])
    plan = review.ring_preview(extents, diameter_m=0.25, obj_id=1)
    poses = plan["T_object_cam"]
    assert poses.shape == (20, 4, 4)
    g = review.overlay_geometry(extents, "none", camera_poses=poses, candidate_positions=plan["positions"])
    assert g.segments["ring"].shape == (20 * 9, 2, 3)
    assert g.points["candidates"].shape == (500, 3)
    # frustum apexes are the camera centres, in Blender axes
    apexes = g.segments["ring"].reshape(20, 9, 2, 3)[:, 0, 0]
    assert np.allclose(apexes, gltf_to_blender_points(poses[:, :3, 3]))
    # every camera is above the ground plane (Blender z > 0) at elevation 15°..75°
    elev = np.degrees(np.arcsin(apexes[:, 2] / np.linalg.norm(apexes, axis=1)))
    assert elev.min() >= 15.0 - 1e-9 and elev.max() <= 75.0 + 1e-9
    # the frustum opens towards the object: its image rectangle is nearer the origin
    base = g.segments["ring"].reshape(20, 9, 2, 3)[:, 0, 1]
    assert np.all(np.linalg.norm(base, axis=1) < np.linalg.norm(apexes, axis=1))
    assert [t for layer, _, t in g.labels if layer == "ring"] == [str(k) for k in range(1, 21)]


def test_panel_summary(catalog):
    session = review.ReviewSession(catalog.root)
    session.mark_loaded("box-a")
    session.update("box-a", lambda e: setattr(e, "delta", review.rotate_delta(e.delta, "y", 90.0)))
    info = review.panel_summary(session, check_disk=True)
    assert info.position == "1 / 3" and info.record == "box-a" and info.dirty and info.dirty_count == 1
    assert info.pending == ["pose: rotated 90°"]  # box symmetry maps onto itself under 90° about y
    assert info.warnings == ["missing-texture: lid.png"] and not info.reviewed
    assert info.changed_on_disk == [] and info.size.startswith("0.200 × 0.100 × 0.050")
    assert str(info.progress) == "1 / 3 reviewed (1 / 3 in filter)"
    assert list(info.to_dict()) == ["position", "progress", "filter", "record", "dirty_count", "category", "symmetry",
                                    "pending", "dirty", "size", "scale", "provenance", "warnings", "reviewed",
                                    "changed_on_disk", "confidence", "frame"]
    assert info.confidence == "0.00" and info.frame == "auto"  # a catalog without orientation figures
    assert info.to_dict()["pending"] == info.pending
    empty = review.panel_summary(review.ReviewSession(catalog.root, review.RecordFilter(category="no-such-category")))
    assert empty.record is None and empty.pending == [] and not empty.dirty
    assert list(empty.to_dict()) == ["position", "progress", "filter", "record", "dirty_count"]
