"""Manual edits: pure frame edits, ``annotate_record`` and ``poseforge annotate``."""
from __future__ import annotations

import argparse

import numpy as np
import pytest
import trimesh
from asset_fixtures import glb_bytes, l_shape, similarity, textured

from pipeline.assets import edits
from pipeline.assets.catalog import Catalog
from pipeline.assets.export import load_glb_parts, read_ply_mm
from pipeline.assets.ingest import SourceItem, ingest
from pipeline.assets.loading import join_parts, load_model
from pipeline.commands import annotate as annotate_cmd
from pipeline.core.errors import InputError
from pipeline.core.frames import make_similarity, similarity_scale
from pipeline.core.io_utils import read_json


def _cli(argv):
    parser = argparse.ArgumentParser()
    annotate_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(["annotate", *argv])
    return args.func(args)


# --- pure edits -------------------------------------------------------------------------
@pytest.mark.parametrize("up,forward", [("z", None), ("-y", None), ("x", "z"), ("0,1,1", "1,0,0"), ("-x", "y")])
def test_frame_from_up_forward_maps_axes(up, forward):
    R = edits.frame_from_up_forward(up, forward)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R @ edits.parse_direction(up), [0, 1, 0])
    if forward is not None:
        f = edits.parse_direction(forward)
        f = f - f.dot(edits.parse_direction(up)) * edits.parse_direction(up)
        assert np.allclose(R @ (f / np.linalg.norm(f)), [1, 0, 0])


def test_up_only_is_the_smallest_tilt():
    # an upright mug knocked over forward (up now along -x... ) is stood up without spinning
    R = edits.frame_from_up_forward("x")
    assert np.allclose(R, edits.rotation_matrix("z", 90))
    assert np.allclose(edits.frame_from_up_forward("-y"), edits.rotation_matrix("x", 180))
    assert np.allclose(edits.frame_from_up_forward("y"), np.eye(3))


@pytest.mark.parametrize("label,step,expected", [
    ("y-cone", "x:90", "z-cone"), ("y-cone", "z:90", "x-cone"), ("y-half", "z:-90", "x-half"),
    ("y-cylinder", "x:90", "z-cylinder"), ("box", "y:90", "box"), ("y-quarter", "y:90", "y-quarter"),
    ("x-half+y-quarter", "z:90", "x-quarter+y-half"), ("none", "x:90", "none"),
])
def test_rotate_symmetry_follows_the_axes(label, step, expected):
    axis, deg = edits.parse_rotation(step)
    assert edits.rotate_symmetry(label, edits.rotation_matrix(axis, deg)).name == \
        edits.parse_symmetry(expected).name
    assert edits.rotate_symmetry(label, edits.rotation_matrix("x", 30)) is None


def test_parse_errors():
    for bad in ("w", "1,2", "0,0,0"):
        with pytest.raises(ValueError):
            edits.parse_direction(bad)
    for bad in ("x90", "q:90", "x:ninety"):
        with pytest.raises(ValueError):
            edits.parse_rotation(bad)
    with pytest.raises(ValueError, match="parallel"):
        edits.frame_from_up_forward("x", "-x")


def test_recenter_and_scale_helpers():
    pts = np.array([[0.0, 0, 0], [2, 4, 6]])
    E = edits.recenter(make_similarity(scale=0.5), pts)
    out = trimesh.transform_points(pts, E)
    assert np.allclose(out, [[-0.5, -1, -1.5], [0.5, 1, 1.5]])
    assert np.isclose(similarity_scale(E), 0.5)


# --- annotate_record --------------------------------------------------------------------
@pytest.fixture()
def catalog(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.2, sections=32)  # plain: rotationally symmetric
    cyl.apply_transform(similarity(((0, 0, 1), 0.3), 1.0, (0.1, 0.2, 0.3)))
    (src / "bottle.glb").write_bytes(glb_bytes(cyl))
    lshape = textured(l_shape())
    (src / "drill.glb").write_bytes(glb_bytes(lshape))
    # the cylinder's axis is z in a y-up GLB (lying, on purpose): geometry decides its up
    items = [SourceItem(str(src / "bottle.glb"), record_id="bottle", category="bottle", source_up="auto"),
             SourceItem(str(src / "drill.glb"), record_id="drill", category="drill")]
    ingest(items, tmp_path / "cat", workers=1)
    return tmp_path / "cat"


def _canonical_vertices(cat_dir, rid):
    return join_parts(load_glb_parts(cat_dir / "models" / rid / "model.glb")).vertices


def _check_consistent(cat_dir, rec):
    """model.glb = T_canonical(source), model.ply = glb in mm, origin at the box centre."""
    src = load_model(rec.source_path).mesh.vertices
    glb = _canonical_vertices(cat_dir, rec.id)
    T = rec.T
    assert np.allclose(glb, src @ T[:3, :3].T + T[:3, 3], atol=2e-6)
    ply, _ = read_ply_mm(cat_dir / rec.files["ply"])
    assert np.allclose(ply / 1000.0, glb, atol=2e-6)
    assert np.allclose(glb.max(0) + glb.min(0), 0.0, atol=2e-6)
    assert np.allclose(rec.size, np.ptp(glb, axis=0), atol=1e-6)
    info = read_json(cat_dir / "models_info.json")[str(rec.obj_id)]
    assert np.isclose(info["size_x"], rec.size[0] * 1000) and np.isclose(info["diameter"], rec.diameter * 1000)


def test_rotation_edit_rewrites_files_and_maps_symmetry(catalog):
    before = Catalog.load(catalog).get("bottle")
    assert before.symmetry in ("y-cone", "y-cylinder")
    v0 = _canonical_vertices(catalog, "bottle")
    rec = edits.annotate_record(catalog, "bottle", rotate=["x:90"])
    R = edits.rotation_matrix("x", 90)
    v1 = _canonical_vertices(catalog, "bottle")
    assert np.allclose(v1, v0 @ R.T, atol=2e-6)
    assert rec.symmetry == before.symmetry.replace("y-", "z-")
    assert rec.provenance == {"pose": "manual", "symmetry": "auto", "scale": "auto"}
    assert np.allclose(rec.size, [before.size[0], before.size[2], before.size[1]], atol=1e-6)
    assert rec.edits == [{"rotate": ["x:90"]}]
    _check_consistent(catalog, rec)
    # and back, through --up: the object's up is now the current +z
    rec = edits.annotate_record(catalog, "bottle", up="z", symmetry="y-cone")
    assert np.allclose(_canonical_vertices(catalog, "bottle"), v0, atol=2e-6)
    assert rec.symmetry == "y-cone" and rec.provenance["symmetry"] == "manual"
    _check_consistent(catalog, Catalog.load(catalog).get("bottle"))


def test_arbitrary_up_recentres_and_keeps_files_consistent(catalog):
    rec = edits.annotate_record(catalog, "drill", up="0.2,1,0.1", forward="1,0,0.3")
    assert rec.provenance["pose"] == "manual"
    _check_consistent(catalog, rec)


def test_scale_edits(catalog):
    rec = edits.annotate_record(catalog, "drill", size=0.3)
    assert np.isclose(max(rec.size), 0.3) and rec.scale["method"] == "manual-size"
    assert rec.provenance["scale"] == "manual"
    _check_consistent(catalog, rec)
    rec = edits.annotate_record(catalog, "drill", scale=0.5)  # metres per source unit
    assert np.isclose(similarity_scale(rec.T), 0.5) and np.isclose(max(rec.size), 0.5 * 0.2, atol=1e-6)  # L of 0.2 units
    rec = edits.annotate_record(catalog, "drill", scale_from_category=True)
    assert np.isclose(max(rec.size), 0.25) and rec.scale["method"] == "category-prior"
    _check_consistent(catalog, rec)
    with pytest.raises(InputError, match="only one of"):
        edits.annotate_record(catalog, "drill", scale=1.0, size=0.2)


def test_flip_forward_and_cli(catalog, capsys):
    v0 = _canonical_vertices(catalog, "drill")
    assert _cli(["drill", "--catalog", str(catalog), "--flip-forward", "--symmetry", "none", "--category", "power_drill"]) == 0
    v1 = _canonical_vertices(catalog, "drill")
    assert np.allclose(v1, v0 * [-1, 1, -1], atol=2e-6)
    rec = Catalog.load(catalog).get("drill")
    assert rec.category == "power_drill" and rec.provenance["category"] == "manual"
    assert "drill: symmetry none" in capsys.readouterr().out
    with pytest.raises(InputError, match="no record 'nope'"):
        _cli(["nope", "--catalog", str(catalog), "--rotate", "x:90"])
    with pytest.raises(InputError, match="cannot parse symmetry"):
        _cli(["drill", "--catalog", str(catalog), "--symmetry", "wobbly"])
    with pytest.raises(InputError, match="nothing to change"):
        _cli(["drill", "--catalog", str(catalog)])


def test_redetected_symmetry_after_a_free_rotation_uses_the_texture(tmp_path):
    """A box printed red on its +x end is `x-half` (the print breaks the flips about y and
    z); after a 1° turn the label is re-detected — colour-aware, so it stays `x-half`."""
    from pipeline.assets.catalog import Catalog
    from pipeline.assets.ingest import SourceItem, ingest

    box = trimesh.creation.box((0.3, 0.1, 0.15))  # distinct sides: plain, it would be `box`
    centres = box.triangles_center
    colors = np.where(centres[:, :1] > 0.149, [[220, 20, 20, 255]], [[200, 200, 200, 255]]).astype(np.uint8)
    box.visual = trimesh.visual.ColorVisuals(box, face_colors=colors)
    src = tmp_path / "printed.glb"
    src.write_bytes(glb_bytes(box))
    ingest([SourceItem(str(src))], tmp_path / "cat", workers=1)
    rec = next(iter(Catalog.load(tmp_path / "cat")))
    assert rec.symmetry == "x-half"
    after = edits.annotate_record(tmp_path / "cat", rec.id, rotate=["y:1"])
    assert after.symmetry == "x-half" and after.provenance["symmetry"] == "auto"


def test_an_interrupted_edit_never_leaves_files_and_record_disagreeing(tmp_path, monkeypatch):
    """Killed between writing the model files and the catalog: the next ingest notices
    the files were written for another version of the record and rebuilds them from the
    record, so `model.ply` again equals the record's T_canonical applied to the source."""
    from pipeline.assets.catalog import Catalog
    from pipeline.assets.ingest import SourceItem, ingest
    from pipeline.core.frames import source_to_canonical_points

    src = tmp_path / "l.glb"
    src.write_bytes(glb_bytes(textured(l_shape())))
    ingest([SourceItem(str(src))], tmp_path / "cat", workers=1)
    rid = next(iter(Catalog.load(tmp_path / "cat"))).id

    def killed(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(Catalog, "save", killed)
    with pytest.raises(KeyboardInterrupt):
        edits.annotate_record(tmp_path / "cat", rid, rotate=["y:90"])
    monkeypatch.undo()
    ingest([SourceItem(str(src))], tmp_path / "cat", workers=1)
    rec = Catalog.load(tmp_path / "cat").get(rid)
    ply = trimesh.load(tmp_path / "cat" / rec.files["ply"], force="mesh", process=False)
    source = trimesh.load(src, force="mesh", process=False)
    expected_mm = source_to_canonical_points(source.vertices, rec.T) * 1000.0
    np.testing.assert_allclose(np.sort(ply.vertices, axis=0), np.sort(expected_mm, axis=0), atol=1e-2)


def test_confirm_marks_the_frame_checked_without_moving_it(tmp_path):
    from pipeline.assets.catalog import Catalog
    from pipeline.assets.ingest import SourceItem, ingest
    from pipeline.cli import main as poseforge

    src = tmp_path / "l.glb"
    src.write_bytes(glb_bytes(textured(l_shape())))
    ingest([SourceItem(str(src))], tmp_path / "cat", workers=1)
    before = next(iter(Catalog.load(tmp_path / "cat")))
    ply_before = (tmp_path / "cat" / before.files["ply"]).read_bytes()
    assert before.provenance["pose"] == "auto"
    assert poseforge(["annotate", "--catalog", str(tmp_path / "cat"), before.id, "--confirm"]) == 0
    after = Catalog.load(tmp_path / "cat").get(before.id)
    assert after.provenance["pose"] == "manual" and after.provenance["symmetry"] == before.provenance["symmetry"]
    np.testing.assert_allclose(after.T, before.T, atol=1e-12)
    mesh_before = trimesh.load(trimesh.util.wrap_as_stream(ply_before), file_type="ply", process=False, force="mesh")
    mesh_after = trimesh.load(tmp_path / "cat" / after.files["ply"], process=False, force="mesh")
    np.testing.assert_allclose(mesh_after.vertices, mesh_before.vertices, atol=1e-6)


# --- apply_edit: the one edit API -----------------------------------------------------------
def test_apply_edit_takes_a_similarity_delta(catalog):
    """A delta with a move and a scale: rotation and scale kept, re-centred, scale recorded
    as a factor set by hand; the request is logged as given."""
    before = Catalog.load(catalog).get("drill")
    v0 = _canonical_vertices(catalog, "drill")
    R = edits.rotation_matrix("y", 90.0)
    delta = make_similarity(R, scale=2.0, t=(0.5, -0.1, 0.2))
    rec = edits.apply_edit(catalog, "drill", delta, provenance=edits.EditProvenance(request={"delta": delta}))
    v1 = _canonical_vertices(catalog, "drill")
    expected = v0 @ (2.0 * R).T
    expected -= (expected.max(0) + expected.min(0)) / 2.0
    assert np.allclose(v1, expected, atol=2e-6)
    assert rec.scale["method"] == "manual-factor" and np.isclose(rec.scale["factor"], 2.0 * before.scale["factor"])
    assert rec.provenance["pose"] == rec.provenance["scale"] == "manual" and rec.provenance["symmetry"] == "auto"
    assert np.allclose(rec.edits[-1]["delta"], delta)
    _check_consistent(catalog, rec)


def test_apply_edit_refuses_bad_edits_and_writes_nothing(catalog):
    ply = (catalog / "models" / "drill" / "model.ply").read_bytes()
    cat_json = (catalog / "catalog.json").read_bytes()
    with pytest.raises(InputError, match="mirrored") as err:
        edits.apply_edit(catalog, "drill", np.diag([-1.0, 1.0, 1.0, 1.0]))
    assert "catalog.json" in str(err.value)
    with pytest.raises(InputError, match="non-uniformly"):
        edits.apply_edit(catalog, "drill", np.diag([1.0, 2.0, 1.0, 1.0]))
    with pytest.raises(InputError, match="last row"):
        edits.apply_edit(catalog, "drill", np.vstack([np.eye(4)[:3], [0.1, 0.0, 0.0, 1.0]]))
    with pytest.raises(InputError, match="scale provenance"):  # says 1 m per unit, the delta doubles it
        edits.apply_edit(catalog, "drill", make_similarity(scale=2.0),
                         provenance=edits.EditProvenance(scale=edits.ScaleChange("manual-factor", 1.0)))
    with pytest.raises(InputError, match="cannot parse symmetry"):
        edits.apply_edit(catalog, "drill", np.eye(4), symmetry="wobbly")
    assert (catalog / "models" / "drill" / "model.ply").read_bytes() == ply
    assert (catalog / "catalog.json").read_bytes() == cat_json


def test_request_and_delta_paths_agree(catalog):
    """annotate_record (flags) = edit_from_request + apply_edit: the delta it builds for
    --up/--forward and --size is the rotation and scale the flags say."""
    cat = Catalog.load(catalog)
    rec = cat.get("drill")
    points = edits.model_points(cat, "drill")
    edit = edits.edit_from_request(rec, points, up="z", forward="x", size=0.5, symmetry="none")
    delta, label, prov = edit.delta, edit.symmetry, edit.provenance
    assert edit.confirm_pose is False  # --confirm is no part of the request
    R = edits.frame_from_up_forward("z", "x")
    k = 0.5 / np.ptp(points @ R.T, axis=0).max()
    assert np.allclose(delta[:3, :3], k * R, atol=1e-12) and np.allclose(delta[:3, 3], 0.0)
    assert label == "none" and prov.request == {"up": "z", "forward": "x", "symmetry": "none", "size": 0.5}
    assert prov.scale.method == "manual-size" and prov.scale.size_m == 0.5
    assert np.isclose(prov.scale.metres_per_unit, similarity_scale(rec.T) * k)
