"""Review sheets (``poseforge review-sheet``): the views are checked against the geometry
(silhouettes against the projected vertices, extents against the record's size), the PNG
is re-read, and the order is least confident first."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from pipeline.assets.catalog import Catalog, CatalogRecord
from pipeline.assets.export import extents_and_diameter, write_model_files
from pipeline.cli import main as poseforge
from pipeline.core.frames import invert_transform, project_points
from pipeline.geometry import model_views
from pipeline.review import sheet


def posed_mesh() -> trimesh.Trimesh:
    """An L-shaped, box-centred solid of distinct extents (x 0.3, y 0.2, z 0.1 m): a block
    with a post on its +x, +z corner, so every view tells its axes apart."""
    block = trimesh.creation.box(extents=(0.3, 0.1, 0.1))
    post = trimesh.creation.box(extents=(0.06, 0.1, 0.04)).apply_translation((0.12, 0.1, 0.03))
    mesh = trimesh.util.concatenate([block, post])
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def projected_box(rv, points) -> tuple[float, float, float, float]:
    T = invert_transform(rv.T_world_cam)
    px = project_points(rv.K, points @ T[:3, :3].T + T[:3, 3])
    return px[:, 0].min(), px[:, 1].min(), px[:, 0].max(), px[:, 1].max()


def mask_box(mask) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(mask)
    return xs.min(), ys.min(), xs.max(), ys.max()


def test_views_match_the_geometry():
    mesh = posed_mesh()
    views = {rv.view.name: rv for rv in model_views.render_views(mesh, size=200)}
    assert set(views) == {"front", "side", "top"}
    ext = np.ptp(mesh.vertices, axis=0)
    for name, (h_axis, v_axis) in {"front": (2, 1), "side": (0, 1), "top": (2, 0)}.items():
        rv = views[name]
        got = mask_box(rv.mask)
        want = projected_box(rv, mesh.vertices)
        # the silhouette spans the projected model, to the pixel (pixel centres at integers)
        assert np.allclose(got, want, atol=1.0), (name, got, want)
        w, h = got[2] - got[0] + 1, got[3] - got[1] + 1
        assert w / h == pytest.approx(ext[h_axis] / ext[v_axis], rel=0.06), name  # nearly orthographic
        # the axes are drawn: pure red / green / blue pixels, the model stays grey
        img = rv.image.astype(int)
        for k, rgb in enumerate(model_views.AXIS_RGB):
            assert np.all(img == rgb, axis=-1).sum() > 10, (name, k)
        grey = (img[..., 0] == img[..., 1]) & (img[..., 1] == img[..., 2])
        assert grey[rv.mask].mean() > 0.9
    # where things are: the post (+x, +y) shows right in the side view (forward to the right),
    # up the image in front and side, and the +z side is on the left of the front view
    side, front, top = views["side"], views["front"], views["top"]
    post = mesh.vertices[mesh.vertices[:, 1] > 0.06]
    for rv in (side, front):
        assert projected_box(rv, post)[3] < rv.mask.shape[0] / 2  # the post's lowest point is above the centre
    assert projected_box(side, post)[0] > side.mask.shape[1] / 2
    assert projected_box(front, post)[2] < front.mask.shape[1] / 2
    assert projected_box(top, post)[3] < top.mask.shape[0] / 2  # forward up the top view


def make_catalog(root, confidences: dict) -> Catalog:
    """Records of differently sized boxes with the given review confidences."""
    cat = Catalog(root)
    for obj_id, (rid, conf) in enumerate(confidences.items(), start=1):
        size = (0.1 + 0.05 * obj_id, 0.3 - 0.04 * obj_id, 0.08)
        mesh = trimesh.creation.box(extents=size)
        files = write_model_files(cat.model_dir(rid), [mesh])
        ext, diameter = extents_and_diameter(mesh.vertices)
        cat.records[rid] = CatalogRecord(
            id=rid, obj_id=obj_id, source_path=f"/src/{rid}.obj", source_sha256=f"{obj_id:064x}",
            T_canonical=np.eye(4).tolist(), size=[float(v) for v in ext], diameter=float(diameter),
            symmetry="box", category="crate <&>", files=files, warnings=["near-tie: forward"],
            orientation={"up_source": "stability", "up_confidence": conf, "forward_confidence": 0.9})
    cat.save()
    return cat


def test_sheet_png_rows_least_confident_first_and_views_against_the_size(tmp_path):
    confidences = {"a": 0.9, "b": 0.2, "c": 0.5}
    cat = make_catalog(tmp_path / "catalog", confidences)
    report = sheet.write_review_sheets(cat.root, tmp_path / "sheets", size=120)
    rows = report.rows["crate <&>"]
    assert [r.record_id for r in rows] == ["b", "c", "a"]
    assert report.pages["crate <&>"] == ["crate.png"]
    png = np.asarray(Image.open(tmp_path / "sheets" / "crate.png").convert("RGB")).astype(int)
    assert png.shape[1] == 3 * 120 + sheet.TEXT_WIDTH
    grey = (png[..., 0] == png[..., 1]) & (png[..., 1] == png[..., 2]) & (png[..., 0] != model_views.BACKGROUND[0])
    for row in rows:
        rec = cat.get(row.record_id)
        x0, y0 = row.tiles["front"]
        tile = grey[y0:y0 + 120, x0:x0 + 120]
        bx = mask_box(tile)
        # front view: image width is the z extent, height the y extent
        assert (bx[2] - bx[0] + 1) / (bx[3] - bx[1] + 1) == pytest.approx(rec.size[2] / rec.size[1], rel=0.08)
        x0, y0 = row.tiles["top"]
        bx = mask_box(grey[y0:y0 + 120, x0:x0 + 120])
        assert (bx[3] - bx[1] + 1) / (bx[2] - bx[0] + 1) == pytest.approx(rec.size[0] / rec.size[2], rel=0.08)
    page = (tmp_path / "sheets" / "index.html").read_text()
    assert "src='crate.png'" in page and "crate &lt;&amp;&gt;" in page and "<&>" not in page
    assert all(f"<td>{rid}</td>" in page for rid in confidences)


def test_pages_missing_models_and_the_command(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sheet, "ROWS_PER_PAGE", 2)
    cat = make_catalog(tmp_path / "catalog", {"a": 0.9, "b": 0.2, "c": 0.5})
    (cat.root / "models" / "c" / "model.glb").unlink()
    assert poseforge(["review-sheet", "--catalog", str(cat.root), "--out", str(tmp_path / "out"), "-q"]) == 0
    assert "3 models in 1 categories on 2 sheets (1 could not be drawn)" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "out").glob("*.png")) == ["crate-2.png", "crate.png"]
    assert Image.open(tmp_path / "out" / "crate-2.png").size[1] == sheet.HEADER_HEIGHT + 160  # one row
    report = sheet.write_review_sheets(cat.root, tmp_path / "o3", size=64)
    broken = next(r for r in report.rows["crate <&>"] if r.record_id == "c")
    assert broken.error is not None and "model.glb" in broken.error and broken.lines[1].startswith("cannot draw")
    assert poseforge(["review-sheet", "--catalog", str(cat.root), "--out", str(tmp_path / "o2"),
                      "--category", "nothing"]) == 2
    assert "no record of category 'nothing'" in capsys.readouterr().err
