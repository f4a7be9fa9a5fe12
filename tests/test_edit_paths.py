"""One edit model: the same edit saved through ``poseforge annotate`` (flags → delta →
``apply_edit``) and through the review UI's session (composed delta → ``apply_edit``)
leaves byte-identical catalogs and model files."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import trimesh
from asset_fixtures import glb_bytes, l_shape, textured

from pipeline import review
from pipeline.assets.catalog import Catalog
from pipeline.assets.edits import model_points, rotation_matrix
from pipeline.assets.export import read_ply_mm
from pipeline.assets.ingest import SourceItem, ingest
from pipeline.cli import main as poseforge

FILES = ("catalog.json", "models_info.json")
MODEL_FILES = ("model.glb", "model.ply")


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    base = tmp_path_factory.mktemp("paths")
    (base / "src").mkdir()
    (base / "src" / "drill.glb").write_bytes(glb_bytes(textured(l_shape())))
    (base / "src" / "tin.glb").write_bytes(glb_bytes(trimesh.creation.box((0.12, 0.07, 0.09))))
    items = [SourceItem(str(base / "src" / "drill.glb"), record_id="drill", category="drill"),
             SourceItem(str(base / "src" / "tin.glb"), record_id="tin", category="box")]
    report = ingest(items, base / "cat", workers=1)
    assert len(report.added) == 2, report.failures
    return base / "cat"


@pytest.fixture
def twins(ingested, tmp_path):
    """Two copies of one catalog: ``cli`` and ``ui``."""
    return tuple(shutil.copytree(ingested, tmp_path / name) for name in ("cli", "ui"))


def assert_same_bytes(a, b, record_ids):
    for name in FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for rid in record_ids:
        for name in MODEL_FILES:
            assert (a / "models" / rid / name).read_bytes() == (b / "models" / rid / name).read_bytes(), (rid, name)


def ui_save(root, rid, operations):
    """Open a review session, apply ``operations(edit, points)`` to the record's pending
    edit (``points``: the loaded model's canonical vertices, m) and save it."""
    session = review.ReviewSession(root)
    session.goto(rid)
    session.mark_loaded(rid)
    points = model_points(session.catalog, rid)
    session.update(rid, lambda edit: operations(edit, points))
    return session.save(rid)


def ply_m(root, rid):
    return read_ply_mm(Catalog(root).ply_path(rid))[0] / 1000.0


def test_rotations_symmetry_and_sizes_save_identically(twins):
    cli, ui = twins
    rid = "drill"
    before = Catalog.load(cli).get(rid)
    ply_before = ply_m(cli, rid)
    # 1. two quarter turns and a symmetry label stated in the new frame
    assert poseforge(["annotate", rid, "--catalog", str(cli), "--rotate", "z:90", "--rotate", "x:-90",
                      "--symmetry", "x-half"]) == 0
    ui_save(ui, rid, lambda e, _: (e.rotate("z", 90.0), e.rotate("x", -90.0), e.set_symmetry("x-half")))
    assert_same_bytes(cli, ui, [rid])
    rec = Catalog.load(ui).get(rid)
    R = rotation_matrix("x", -90.0) @ rotation_matrix("z", 90.0)
    assert np.allclose(ply_m(ui, rid), ply_before @ R.T, atol=2e-6)  # the right edit, not only the same one
    assert np.allclose(rec.T[:3, :3], R @ before.T[:3, :3], atol=1e-12)
    assert rec.edits[-1] == {"rotate": ["z:90", "x:-90"], "symmetry": "x-half"}
    assert rec.provenance["pose"] == rec.provenance["symmetry"] == "manual"
    # 2. a typed size (largest side)
    assert poseforge(["annotate", rid, "--catalog", str(cli), "--size", "0.3", "--symmetry", "x-half"]) == 0
    ui_save(ui, rid, lambda e, pts: e.rescale(pts, 0.3, "max", "manual-size"))
    assert_same_bytes(cli, ui, [rid])
    rec = Catalog.load(ui).get(rid)
    assert max(rec.size) == pytest.approx(0.3, abs=1e-9) and rec.scale["method"] == "manual-size"
    assert rec.scale["size_m"] == 0.3 and rec.edits[-1] == {"symmetry": "x-half", "size": 0.3}
    # 3. the category's size prior, then a half turn about up
    assert poseforge(["annotate", rid, "--catalog", str(cli), "--size-from-category", "--symmetry", "x-half"]) == 0
    ui_save(ui, rid, lambda e, pts: e.rescale(pts, review.category_size_target(Catalog.load(ui).get(rid)), "max",
                                              "category-prior"))
    assert_same_bytes(cli, ui, [rid])
    assert Catalog.load(ui).get(rid).scale["method"] == "category-prior"
    assert poseforge(["annotate", rid, "--catalog", str(cli), "--rotate", "y:180", "--symmetry", "x-half"]) == 0
    ui_save(ui, rid, lambda e, _: e.flip_forward())
    assert_same_bytes(cli, ui, [rid])


def test_accept_and_symmetry_only_save_identically(twins):
    cli, ui = twins
    label = Catalog.load(cli).get("tin").symmetry
    assert poseforge(["annotate", "tin", "--catalog", str(cli), "--confirm", "--symmetry", label]) == 0
    ui_save(ui, "tin", lambda e, _: setattr(e, "accepted", True))
    assert_same_bytes(cli, ui, ["tin", "drill"])
    rec = Catalog.load(ui).get("tin")
    assert rec.provenance["pose"] == rec.provenance["symmetry"] == "manual" and rec.edits == [{"symmetry": label}]
    assert poseforge(["annotate", "tin", "--catalog", str(cli), "--symmetry", "y-quarter"]) == 0
    ui_save(ui, "tin", lambda e, _: e.set_symmetry("y-quarter"))
    assert_same_bytes(cli, ui, ["tin", "drill"])
    assert Catalog.load(ui).get("tin").symmetry == "y-quarter"
