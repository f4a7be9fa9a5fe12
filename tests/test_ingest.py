"""Batch ingest: records and model files, bad input, resume, manual edits, parallel workers."""
from __future__ import annotations

import argparse
import json
import os

import numpy as np
import pytest
import trimesh
from asset_fixtures import glb_bytes, l_shape, similarity, textured, two_part_scene, write_obj

from pipeline.assets import ingest as ingest_mod
from pipeline.assets.catalog import Catalog
from pipeline.assets.edits import annotate_record
from pipeline.assets.export import read_ply_mm
from pipeline.assets.ingest import IngestOptions, SourceItem, collect_sources, ingest, record_id_for
from pipeline.commands import ingest as ingest_cmd
from pipeline.core.errors import InputError
from pipeline.core.io_utils import read_json, sha256_file


def _cli(argv):
    parser = argparse.ArgumentParser()
    ingest_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(["ingest", *argv])
    return args.func(args)


def _glb_vertices(path) -> np.ndarray:
    scene = trimesh.load(str(path), force="scene", process=False)
    return np.vstack([trimesh.transform_points(scene.geometry[g].vertices, scene.graph[n][0])
                      for n in sorted(scene.graph.nodes_geometry) for g in [scene.graph[n][1]]])


@pytest.fixture()
def sources(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    T_l = similarity(((1, 2, 3), 0.7), 1.0, (0.3, -0.2, 0.5))
    lshape = textured(l_shape())
    lshape.apply_transform(T_l)
    (src / "drill.glb").write_bytes(glb_bytes(lshape))
    scene, _ = two_part_scene()
    (src / "two_part.glb").write_bytes(glb_bytes(scene))
    can = trimesh.creation.cylinder(radius=33.0, height=122.0, sections=48)  # millimetres, z axis
    can.export(src / "can_mm.stl")
    # bad input, each built here
    good = glb_bytes(trimesh.creation.box((1, 1, 1)))
    (src / "truncated.glb").write_bytes(good[: len(good) // 2])
    (src / "empty.obj").write_text("# empty\n")
    trimesh.PointCloud(np.random.default_rng(1).random((10, 3))).export(src / "points.ply")
    write_obj(src / "allnan.obj", np.full((3, 3), np.nan), [[0, 1, 2]])
    return src


def test_ingest_folder_records_files_and_failures(tmp_path, sources):
    cat_dir = tmp_path / "cat"
    assert _cli([str(sources), "--catalog", str(cat_dir), "--workers", "1", "-q"]) == 0
    cat = Catalog.load(cat_dir)
    assert sorted(r.source_path.split("/")[-1] for r in cat) == ["can_mm.stl", "drill.glb", "two_part.glb"]
    failures = read_json(cat_dir / "failures.json")
    assert sorted(os.path.basename(f["file"]) for f in failures) == ["allnan.obj", "empty.obj", "points.ply", "truncated.glb"]
    reasons = {os.path.basename(f["file"]): f["reason"] for f in failures}
    assert "truncated" in reasons["truncated.glb"] and "empty scene" in reasons["empty.obj"]
    assert "points or lines" in reasons["points.ply"] and "finite" in reasons["allnan.obj"]
    assert [r.obj_id for r in cat] == [1, 2, 3]  # sorted source order
    info = read_json(cat_dir / "models_info.json")
    for rec in cat:
        assert rec.id == record_id_for(rec.source_path, sha256_file(rec.source_path))
        assert rec.source_sha256 == sha256_file(rec.source_path)
        src = ingest_mod.load_model(rec.source_path).mesh.vertices
        glb = _glb_vertices(cat_dir / rec.files["glb"])
        ply_mm, _ = read_ply_mm(cat_dir / rec.files["ply"])
        # model.glb is exactly T_canonical applied to the source; model.ply is it in mm
        T = rec.T
        assert np.allclose(glb, src @ T[:3, :3].T + T[:3, 3], atol=1e-6)
        assert np.allclose(ply_mm / 1000.0, glb, atol=1e-6)
        # canonical origin = bounding-box centre; size = extents; diameter = max distance
        assert np.allclose((glb.max(0) + glb.min(0)) / 2, 0, atol=1e-6)
        assert np.allclose(rec.size, np.ptp(glb, axis=0), atol=1e-6)
        dmax = np.linalg.norm(glb[:, None] - glb[None], axis=-1).max()
        assert np.isclose(rec.diameter, dmax, rtol=1e-6)
        mi = info[str(rec.obj_id)]
        assert np.isclose(mi["diameter"], rec.diameter * 1000) and np.isclose(mi["size_x"], rec.size[0] * 1000)
        assert np.isclose(mi["min_y"], -rec.size[1] * 500)
        assert set(rec.provenance.values()) == {"auto"}
        assert set(rec.counts) == {"vertices", "faces", "parts", "textures"}
    by_name = {r.source_path.split("/")[-1]: r for r in cat}
    # millimetre STL: unit guessed, metric size right; the can is a cylinder about up
    can = by_name["can_mm.stl"]
    assert can.scale["method"] == "unit-guess" and can.scale["factor"] == 0.001
    assert np.allclose(sorted(can.size), [0.066, 0.066, 0.122], atol=2e-4) and np.isclose(can.size[1], 0.122, atol=1e-6)
    assert can.symmetry == "y-cylinder"
    assert by_name["two_part.glb"].counts["parts"] == 2 and by_name["two_part.glb"].counts["textures"] == 1
    assert by_name["drill.glb"].symmetry == "none"
    assert by_name["drill.glb"].scale["method"] == "declared-metres"


def test_failures_of_earlier_runs_stay_listed_until_their_source_is_tried_again(tmp_path, sources):
    """Ingesting a second folder into a catalog keeps the first folder's broken files in
    failures.json; re-ingesting the first folder after a fix drops the fixed one only."""
    cat_dir = tmp_path / "cat"
    assert _cli([str(sources), "--catalog", str(cat_dir), "--workers", "1", "-q"]) == 0
    first = {os.path.basename(f["file"]): f["reason"] for f in read_json(cat_dir / "failures.json")}
    assert sorted(first) == ["allnan.obj", "empty.obj", "points.ply", "truncated.glb"]
    more = tmp_path / "more"
    more.mkdir()
    (more / "box.glb").write_bytes(glb_bytes(trimesh.creation.box((0.1, 0.2, 0.3))))
    (more / "broken.glb").write_bytes(b"glTF not really")
    assert _cli([str(more), "--catalog", str(cat_dir), "--workers", "1", "-q"]) == 0
    second = {os.path.basename(f["file"]): f["reason"] for f in read_json(cat_dir / "failures.json")}
    assert {k: second[k] for k in first} == first   # the first run's lines, unchanged
    assert set(second) == set(first) | {"broken.glb"}
    assert len(Catalog.load(cat_dir)) == 4
    # the truncated GLB fixed, the first folder again: its line goes, the others stay
    (sources / "truncated.glb").write_bytes(glb_bytes(trimesh.creation.box((0.2, 0.2, 0.2))))
    assert _cli([str(sources), "--catalog", str(cat_dir), "--workers", "1", "-q"]) == 0
    third = {os.path.basename(f["file"]) for f in read_json(cat_dir / "failures.json")}
    assert third == set(second) - {"truncated.glb"}
    assert len(Catalog.load(cat_dir)) == 5


def test_an_unreadable_failures_file_is_named(tmp_path, sources):
    cat_dir = tmp_path / "cat"
    cat_dir.mkdir()
    (cat_dir / "failures.json").write_text('{"not": "a list"}')
    with pytest.raises(InputError, match="failures.json"):
        ingest([SourceItem(str(sources / "drill.glb"))], cat_dir, workers=1)


def test_strict_exit_code_and_cli_errors(tmp_path, sources):
    assert _cli([str(sources / "empty.obj"), "--catalog", str(tmp_path / "c"), "--workers", "1", "-q", "--strict"]) == 1
    assert _cli([str(sources / "empty.obj"), "--catalog", str(tmp_path / "c"), "--workers", "1", "-q"]) == 0
    (tmp_path / "notes.txt").write_text("x")
    items, failures = collect_sources([tmp_path / "notes.txt", tmp_path / "missing_dir"])
    assert items == [] and [f.reason for f in failures] == ["unsupported format .txt", "no such file or folder"]


def test_rerun_reuses_records_and_does_no_work(tmp_path, sources, monkeypatch):
    cat_dir = tmp_path / "cat"
    items, _ = collect_sources([sources / "drill.glb", sources / "two_part.glb"])
    first = ingest(items, cat_dir, workers=1)
    assert len(first.added) == 2
    before = (cat_dir / "catalog.json").read_bytes()
    mtimes = {p: p.stat().st_mtime_ns for p in (cat_dir / "models").rglob("model.*")}

    def no_work(*a, **k):
        raise AssertionError("a finished model was processed again")

    monkeypatch.setattr(ingest_mod, "process_item", no_work)
    # a copy of a finished file (same sha256) is recognized too
    (sources / "copy").mkdir()
    (sources / "copy" / "drill_copy.glb").write_bytes((sources / "drill.glb").read_bytes())
    again = ingest(items + [SourceItem(str(sources / "copy" / "drill_copy.glb"))], cat_dir, workers=1)
    assert sorted(again.reused) == sorted(first.added) and again.added == [] and again.failures == []
    assert (cat_dir / "catalog.json").read_bytes() == before
    assert mtimes == {p: p.stat().st_mtime_ns for p in (cat_dir / "models").rglob("model.*")}


def test_ctrl_c_keeps_finished_records_and_resumes(tmp_path, sources, monkeypatch):
    cat_dir = tmp_path / "cat"
    items, _ = collect_sources([sources / "drill.glb", sources / "two_part.glb", sources / "can_mm.stl"])
    real_process, processed = ingest_mod.process_item, []

    def interrupted_on_third(item, *a, **k):
        if item.path.endswith("two_part.glb"):
            raise KeyboardInterrupt
        return real_process(item, *a, **k)

    monkeypatch.setattr(ingest_mod, "process_item", interrupted_on_third)
    with pytest.raises(KeyboardInterrupt):
        ingest(items, cat_dir, workers=1)
    cat = Catalog.load(cat_dir)
    assert sorted(r.id.split("-")[0] for r in cat) == ["can_mm", "drill"]
    assert all((cat_dir / f).is_file() for r in cat for f in r.files.values())
    monkeypatch.setattr(ingest_mod, "process_item",
                        lambda item, *a, **k: processed.append(item.path) or real_process(item, *a, **k))
    report = ingest(items, cat_dir, workers=1)
    assert len(report.reused) == 2 and len(report.added) == 1 and processed == [str(sources / "two_part.glb")]
    assert sorted(r.obj_id for r in Catalog.load(cat_dir)) == [1, 2, 3]


def test_killed_during_save_loses_no_finished_model(tmp_path, sources, monkeypatch):
    """A kill while catalog.json is rewritten (simulated: every save after the first
    fails) leaves the old catalog.json whole; the finished models' markers let the next
    ingest commit them without redoing any work."""
    cat_dir = tmp_path / "cat"
    items, _ = collect_sources([sources / "drill.glb", sources / "two_part.glb", sources / "can_mm.stl"])
    real_save, calls = Catalog.save, []

    def save_fails_after_first(self):
        calls.append(1)
        if len(calls) > 1:
            raise KeyboardInterrupt
        real_save(self)

    monkeypatch.setattr(Catalog, "save", save_fails_after_first)
    with pytest.raises(KeyboardInterrupt):
        ingest(items, cat_dir, workers=1)
    monkeypatch.setattr(Catalog, "save", real_save)
    cat = Catalog.load(cat_dir)  # parses: only whole records
    assert len(cat) == 1 and all((cat_dir / f).is_file() for f in next(iter(cat)).files.values())
    assert len(list((cat_dir / "models").rglob("record.json"))) == 2

    def no_work(*a, **k):
        raise AssertionError("a finished model was processed again")

    monkeypatch.setattr(ingest_mod, "process_item", no_work)
    report = ingest(items, cat_dir, workers=1)
    assert len(report.reused) == 3 and report.added == [] and report.failures == []
    cat = Catalog.load(cat_dir)
    assert sorted(r.obj_id for r in cat) == [1, 2, 3]
    assert not list((cat_dir / "models").rglob("record.json"))


def test_manual_edit_never_overwritten(tmp_path, sources):
    cat_dir = tmp_path / "cat"
    item = SourceItem(str(sources / "drill.glb"), record_id="drill-uid", category="drill")
    ingest([item], cat_dir, workers=1)
    edited = annotate_record(cat_dir, "drill-uid", rotate=["y:90"], symmetry="none")
    ingest([item], cat_dir, workers=1)
    rec = Catalog.load(cat_dir).get("drill-uid")
    assert rec.provenance["pose"] == "manual" and np.allclose(rec.T, edited.T)
    # the same uid with changed content: the manual record is kept, a failure line says why
    changed = sources / "drill_v2.glb"
    mesh = l_shape(long=0.25)
    changed.write_bytes(glb_bytes(mesh))
    report = ingest([SourceItem(str(changed), record_id="drill-uid")], cat_dir, workers=1)
    assert report.kept_manual == ["drill-uid"] and report.added == []
    assert "annotated by hand" in read_json(cat_dir / "failures.json")[0]["reason"]
    assert np.allclose(Catalog.load(cat_dir).get("drill-uid").T, edited.T)
    # model files lost: re-ingesting the source rebuilds them with the manual frame
    glb_before = _glb_vertices(cat_dir / "models" / "drill-uid" / "model.glb")
    for f in (cat_dir / "models" / "drill-uid").iterdir():
        f.unlink()
    report = ingest([item], cat_dir, workers=1)
    assert report.kept_manual == ["drill-uid"] and report.added == []
    rec = Catalog.load(cat_dir).get("drill-uid")
    assert rec.provenance["pose"] == "manual" and np.allclose(rec.T, edited.T)
    assert np.allclose(_glb_vertices(cat_dir / "models" / "drill-uid" / "model.glb"), glb_before, atol=1e-6)


def test_large_mesh_is_decimated_and_recorded(tmp_path):
    dense = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    dense.apply_scale((1.0, 1.6, 1.0))
    dense.export(tmp_path / "dense.ply")
    report = ingest([SourceItem(str(tmp_path / "dense.ply"))], tmp_path / "cat",
                    IngestOptions(face_budget=3000), workers=1)
    rec = Catalog.load(tmp_path / "cat").get(report.added[0])
    assert rec.counts["faces"] <= 3000 and rec.proposal["decimated"]
    assert any("decimated from 20480" in w for w in rec.warnings)
    _, faces = read_ply_mm(tmp_path / "cat" / rec.files["ply"])
    assert len(faces) == rec.counts["faces"]
    assert np.allclose(sorted(rec.size), [0.1, 0.1, 0.16], atol=2e-3)


def test_parallel_workers_match_serial(tmp_path, sources):
    items, _ = collect_sources([sources / "drill.glb", sources / "two_part.glb", sources / "can_mm.stl", sources / "empty.obj"])
    serial = ingest(items, tmp_path / "serial", workers=1)
    parallel = ingest(items, tmp_path / "parallel", workers=2)
    assert sorted(serial.added) == sorted(parallel.added) and len(parallel.failures) == 1
    a, b = Catalog.load(tmp_path / "serial"), Catalog.load(tmp_path / "parallel")
    for rec in a:
        other = b.get(rec.id)
        assert other.obj_id == rec.obj_id and other.symmetry == rec.symmetry
        assert np.allclose(other.T, rec.T, atol=1e-9)
    assert json.loads((tmp_path / "parallel" / "models_info.json").read_text()) == json.loads(
        (tmp_path / "serial" / "models_info.json").read_text())


def test_ingest_of_the_samples_matches_their_truth(tmp_path):
    """Every built-in sample: symmetry, metric scale and size as the truth says, and the
    canonical model surface equal to the true canonical surface (up to the symmetry)."""
    from pipeline.assets.samples import write_samples

    truth = write_samples(tmp_path / "samples")
    items, _ = collect_sources([tmp_path / "samples"])
    report = ingest(items, tmp_path / "cat", workers=2)
    assert report.failures == [] and len(report.added) == len(truth)
    cat = Catalog.load(tmp_path / "cat")
    for rec in cat:
        name = os.path.basename(rec.source_path)[:-4]
        t = truth[name]
        assert rec.symmetry == t["symmetry"], name
        assert np.isclose(rec.scale["factor"], t["scale_factor"], rtol=1e-6), name
        assert np.allclose(rec.size, t["size_m"], atol=1e-3), name
        assert rec.counts["parts"] == t["parts"], name
        source = ingest_mod.load_model(rec.source_path).mesh
        true_canonical = source.copy()
        true_canonical.apply_transform(np.asarray(t["T_true_canonical"]))
        ours = trimesh.load(str(tmp_path / "cat" / rec.files["glb"]), force="mesh", process=False)
        pts = ours.sample(1500, seed=0)
        _, dist, _ = trimesh.proximity.closest_point(true_canonical, pts)
        assert dist.mean() < 0.01 * rec.diameter, (name, dist.mean() / rec.diameter)
        # GLBs declare +y: kept where the sample stands on it; the drill is stored rotated
        # on purpose, its declaration topples and stability decides (the record says so)
        o = rec.orientation
        assert o["declared_up"] == [0.0, 1.0, 0.0] and "glTF" in o["declared_by"]
        assert o["up_source"] == ("stability" if name == "drill" else "declared"), name
        assert ("would topple" in o["up_reason"]) == (name == "drill") and 0.0 <= o["up_confidence"] <= 1.0


def test_source_up_option_per_batch_and_per_source(tmp_path, sources):
    """``--source-up z`` declares the STL can's z axis (mm, z-up) as up; ``auto`` makes a
    GLB's declaration count for nothing; a SourceItem's own ``source_up`` wins over the
    batch option; without either an STL declares nothing."""
    assert _cli([str(sources / "can_mm.stl"), "--catalog", str(tmp_path / "z"), "--source-up", "z", "-q"]) == 0
    (rec,) = Catalog.load(tmp_path / "z")
    assert rec.orientation["up_source"] == "declared" and rec.orientation["declared_by"] == "--source-up z"
    assert np.allclose(rec.T[:3, :3] @ [0.0, 0.0, 1.0] / np.linalg.norm(rec.T[:3, 0]), [0.0, 1.0, 0.0], atol=1e-9)
    assert np.allclose(rec.size, [0.066, 0.122, 0.066], atol=1e-3)  # standing, millimetres guessed
    assert _cli([str(sources / "two_part.glb"), "--catalog", str(tmp_path / "auto"), "--source-up", "auto", "-q"]) == 0
    (rec,) = Catalog.load(tmp_path / "auto")
    assert rec.orientation["declared_up"] is None and rec.orientation["up_source"] == "stability"
    assert "--source-up auto" in rec.orientation["declared_by"]
    items = [SourceItem(str(sources / "can_mm.stl"), source_up="y")]
    ingest(items, tmp_path / "item", IngestOptions(source_up="z"), workers=1)
    (rec,) = Catalog.load(tmp_path / "item")
    assert rec.orientation["declared_by"] == "--source-up y"
    ingest([SourceItem(str(sources / "can_mm.stl"))], tmp_path / "plain", workers=1)
    (rec,) = Catalog.load(tmp_path / "plain")
    assert rec.orientation["declared_up"] is None and "stl declares no up axis" in rec.orientation["declared_by"]
    bad = ingest([SourceItem(str(sources / "can_mm.stl"), source_up="x")], tmp_path / "bad", workers=1)
    assert "source up must be one of y, z, auto" in bad.failures[0].reason


def test_diameter_exact_on_small_and_close_on_dense_meshes():
    from scipy.spatial.distance import pdist

    from pipeline.assets.export import extents_and_diameter

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(2000, 3)) * [1.0, 2.0, 3.0]
    ext, d = extents_and_diameter(pts)
    assert np.isclose(d, pdist(pts).max(), rtol=1e-12) and np.allclose(ext, np.ptp(pts, axis=0))
    dense = trimesh.creation.icosphere(subdivisions=6, radius=1.0).vertices * [0.05, 0.1, 0.2]  # 41k vertices
    _, d = extents_and_diameter(dense)
    assert 0.4 * (1 - 1e-4) <= d <= 0.4 + 1e-12
    flat = np.column_stack([rng.random(100), rng.random(100), np.zeros(100)])  # qhull fails on flat sets
    assert np.isclose(extents_and_diameter(flat)[1], pdist(flat).max())


def test_per_source_up_from_the_categories_file(tmp_path, sources):
    """``--categories`` carries a per-source ``source_up`` (JSON entry or third CSV column),
    which overrides ``--source-up`` for that source only; a bad value names the file."""
    from pipeline.core.errors import InputError

    cats = tmp_path / "cats.json"
    cats.write_text(json.dumps({"can_mm": {"category": "can", "source_up": "z"}, "two_part": "toy"}))
    assert _cli([str(sources / "can_mm.stl"), str(sources / "two_part.glb"), "--catalog", str(tmp_path / "cat"),
                 "--categories", str(cats), "--source-up", "auto", "-q"]) == 0
    recs = {r.category: r for r in Catalog.load(tmp_path / "cat")}
    assert recs["can"].orientation["declared_by"] == "--source-up z"
    assert "--source-up auto" in recs["toy"].orientation["declared_by"]
    csv_file = tmp_path / "cats.csv"
    csv_file.write_text("stem,category,source_up\ncan_mm,can,y\ntwo_part,toy\n")
    assert ingest_mod.load_source_up_map(csv_file) == {"can_mm": "y"}
    csv_file.write_text("can_mm,can,up\n")
    with pytest.raises(InputError, match="source_up must be one of y, z, auto, not 'up'") as err:
        ingest_mod.load_source_up_map(csv_file)
    assert str(csv_file) in str(err.value)


def test_a_manual_edit_makes_the_orientation_manual(tmp_path, sources):
    """annotate (and the review UI's save) set the axes by hand: the record's orientation
    says ``manual`` with full confidence and keeps the proposal's figures under ``proposed``."""
    from pipeline import review

    ingest([SourceItem(str(sources / "drill.glb"), record_id="drill")], tmp_path / "cat", workers=1)
    before = Catalog.load(tmp_path / "cat").get("drill").orientation
    assert before["up_source"] in ("declared", "stability") and before["up_confidence"] < 1.0
    annotate_record(tmp_path / "cat", "drill", rotate=["y:90"])
    rec = Catalog.load(tmp_path / "cat").get("drill")
    o = rec.orientation
    assert o["up_source"] == "manual" and o["up_confidence"] == 1.0 and o["forward_sign_guess"] is False
    assert o["proposed"] == before and review.review_confidence(rec) == 1.0
    annotate_record(tmp_path / "cat", "drill", rotate=["y:90"])  # a second edit keeps the first proposal
    assert Catalog.load(tmp_path / "cat").get("drill").orientation["proposed"] == before
