"""Loading any format into one joined mesh; bad input; metric scale decisions."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import trimesh
from asset_fixtures import glb_bytes, make_blender_fixtures, textured, two_part_scene, write_obj

from pipeline.assets import scale as scale_mod
from pipeline.assets.loading import load_model
from pipeline.core.errors import InputError


def _assert_same_points(a, b, atol=1e-6):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.allclose(a, b, atol=atol)


def test_multipart_glb_joined_with_node_transforms(tmp_path):
    scene, world = two_part_scene()
    path = tmp_path / "two.glb"
    path.write_bytes(glb_bytes(scene))
    m = load_model(path)
    assert m.unit == "m" and m.format == "glb" and not m.via_blender
    assert m.counts["parts"] == 2 and m.counts["textures"] == 1
    assert m.counts["faces"] == 12 + len(trimesh.creation.cylinder(radius=1, height=1, sections=24).faces)
    # the joined mesh holds every part's world vertices (parent x child transforms baked)
    expected = np.vstack(world)
    got = m.mesh.vertices
    assert len(got) == len(expected)
    d = np.linalg.norm(got[:, None] - expected[None], axis=-1).min(axis=1)
    assert d.max() < 1e-6
    # parts keep their visuals: one has the image texture, the other the red material
    images = [getattr(p.visual.material, "baseColorTexture", None) for p in m.parts]
    assert sum(i is not None for i in images) == 1
    assert m.warnings == []


def test_obj_stl_ply_load_without_unit(tmp_path):
    box = trimesh.creation.box((30.0, 10.0, 20.0))
    write_obj(tmp_path / "b.obj", box.vertices, box.faces)
    box.export(tmp_path / "b.stl")
    box.export(tmp_path / "b.ply")
    for ext in ("obj", "stl", "ply"):
        m = load_model(tmp_path / f"b.{ext}")
        assert m.unit is None
        assert m.counts["faces"] == 12
        assert np.allclose(np.ptp(m.mesh.vertices, axis=0), [30, 10, 20])


@pytest.mark.parametrize("kind", ["garbage", "truncated", "zero-bytes"])
def test_corrupt_and_truncated_files_raise_one_line(tmp_path, kind):
    good = glb_bytes(trimesh.creation.box((1, 1, 1)))
    data = {"garbage": b"not a mesh at all" * 20, "truncated": good[: len(good) // 2], "zero-bytes": b""}[kind]
    path = tmp_path / f"{kind}.glb"
    path.write_bytes(data)
    with pytest.raises(InputError) as err:
        load_model(path)
    msg = str(err.value)
    assert str(path) in msg and "\n" not in msg
    if kind == "truncated":
        assert "truncated" in msg and str(len(good)) in msg


def test_empty_scene_points_and_lines_are_rejected(tmp_path):
    (tmp_path / "empty.obj").write_text("# nothing here\n")
    with pytest.raises(InputError, match="empty scene"):
        load_model(tmp_path / "empty.obj")
    trimesh.PointCloud(np.random.default_rng(0).random((20, 3))).export(tmp_path / "points.ply")
    with pytest.raises(InputError, match="points or lines"):
        load_model(tmp_path / "points.ply")
    (tmp_path / "lines.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2 3\n")
    with pytest.raises(InputError, match="points or lines"):
        load_model(tmp_path / "lines.obj")


def test_nan_vertices_and_zero_area_faces_removed_with_warnings(tmp_path):
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    v = np.vstack([box.vertices, [[np.nan, 0, 0], [0.0, np.inf, 0.0]], [[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]]])
    n = len(box.vertices)
    bad_faces = [[0, 1, n], [n + 1, 2, 3]]                      # touch NaN / inf vertices
    zero_faces = [[n + 2, n + 3, n + 4], [0, 0, 1]]               # collinear, repeated index
    write_obj(tmp_path / "dirty.obj", v, np.vstack([box.faces, bad_faces, zero_faces]))
    m = load_model(tmp_path / "dirty.obj")
    assert m.counts["faces"] == 12 and m.counts["vertices"] == 8
    assert np.isfinite(m.mesh.vertices).all()
    assert any("2 NaN/inf vertices removed with their 2 faces" in w for w in m.warnings), m.warnings
    assert any("2 zero-area faces removed" in w for w in m.warnings), m.warnings


def test_all_nan_is_an_error(tmp_path):
    write_obj(tmp_path / "nan.obj", np.full((3, 3), np.nan), [[0, 1, 2]])
    with pytest.raises(InputError, match="finite"):
        load_model(tmp_path / "nan.obj")


def test_missing_textures_warn_and_keep_geometry(tmp_path):
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    write_obj(tmp_path / "tex.obj", box.vertices, box.faces, mtl="newmtl m\nKd 1 0 0\nmap_Kd gone.png\n")
    m = load_model(tmp_path / "tex.obj")
    assert m.counts["faces"] == 12
    assert any("missing texture image 'gone.png'" in w for w in m.warnings)
    # glTF with an external image that is not there
    files = trimesh.Scene(textured(box)).export(file_type="gltf")
    gltf = json.loads(files["model.gltf"])
    for name, data in files.items():
        if name != "model.gltf":
            (tmp_path / name).write_bytes(data)
    gltf["images"] = [{"uri": "lost%20texture.png"}]
    (tmp_path / "model.gltf").write_text(json.dumps(gltf))
    m = load_model(tmp_path / "model.gltf")
    assert m.counts["faces"] == 12
    assert any("missing texture image 'lost%20texture.png'" in w for w in m.warnings)


def test_animations_and_skins_warn_and_take_rest_geometry(tmp_path):
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    files = trimesh.Scene(box).export(file_type="gltf", embed_buffers=True)
    gltf = json.loads(files["model.gltf"])
    gltf["animations"] = [{"channels": [], "samplers": []}]
    gltf["skins"] = [{"joints": [0]}]
    (tmp_path / "anim.gltf").write_text(json.dumps(gltf))
    m = load_model(tmp_path / "anim.gltf")
    assert np.allclose(np.ptp(m.mesh.vertices, axis=0), [0.1, 0.2, 0.3])
    assert any("1 animation(s), 1 skin(s) ignored: took the rest pose" in w for w in m.warnings)


def test_face_budget_decimates_or_rejects(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.1)  # 20480 faces
    sphere.export(tmp_path / "dense.ply")
    m = load_model(tmp_path / "dense.ply", face_budget=4000)
    assert m.decimated and 3000 <= m.counts["faces"] <= 4000
    assert any("decimated from 20480 to" in w for w in m.warnings)
    # the decimated surface stays on the sphere (quadric error stays tiny)
    r = np.linalg.norm(m.mesh.vertices, axis=1)
    assert np.abs(r - 0.1).max() < 0.002
    with pytest.raises(InputError, match="20480 faces, above the limit of 4000"):
        load_model(tmp_path / "dense.ply", face_budget=4000, on_large="reject")


def test_decimation_keeps_uv_textures(tmp_path):
    """A dense textured part decimated to the budget keeps its image, and the texture
    coordinates on the decimated surface match the original's at the same place."""
    dense = textured(trimesh.creation.icosphere(subdivisions=5, radius=0.1))  # 20480 faces, planar UVs
    dense.vertices[:, 1] *= 1.5
    (tmp_path / "dense.glb").write_bytes(glb_bytes(dense))
    m = load_model(tmp_path / "dense.glb", face_budget=3000)
    assert m.decimated and m.counts["faces"] <= 3000 and m.counts["textures"] == 1
    assert any("UV textures kept" in w for w in m.warnings), m.warnings
    part = m.parts[0]
    pts, fi = trimesh.sample.sample_surface(part, 1000, seed=0)
    uv_new = np.einsum("ij,ijk->ik", trimesh.triangles.points_to_barycentric(part.triangles[fi], pts), part.visual.uv[part.faces[fi]])
    src = load_model(tmp_path / "dense.glb").parts[0]
    closest, dist, tri = trimesh.proximity.closest_point(src, pts)
    uv_src = np.einsum("ij,ijk->ik", trimesh.triangles.points_to_barycentric(src.triangles[tri], closest), src.visual.uv[src.faces[tri]])
    assert dist.max() < 0.002 and np.median(np.abs(uv_new - uv_src)) < 1e-3


def test_unsupported_and_missing_files(tmp_path):
    (tmp_path / "a.xyz").write_text("1 2 3\n")
    with pytest.raises(InputError, match="unsupported format .xyz"):
        load_model(tmp_path / "a.xyz")
    with pytest.raises(InputError, match="file not found"):
        load_model(tmp_path / "nope.glb")


@pytest.mark.blender
def test_fbx_and_draco_go_through_blender(tmp_path):
    fx = make_blender_fixtures(tmp_path / "fx")
    m = load_model(fx["fbx"])
    assert m.via_blender and m.unit == "m"
    assert any("armature" in w and "rest pose" in w for w in m.warnings), m.warnings
    # Blender z-up cube of 0.2 m at x=0.1 (rest pose, frame-1 armature at origin) → glTF axes
    lo, hi = m.mesh.vertices.min(0), m.mesh.vertices.max(0)
    assert np.allclose(lo, [0.0, -0.1, -0.1], atol=1e-5) and np.allclose(hi, [0.2, 0.1, 0.1], atol=1e-5)
    # the FBX's own axes (Blender's exporter writes up +Y) were applied: the GLB's +y is declared up
    assert m.declared_up == "y" and m.declared_by.startswith("FBX GlobalSettings (up +Y, front "), m.declared_by
    d = load_model(fx["draco"])
    assert d.via_blender and d.declared_up == "y" and d.declared_by == "glTF 2.0 spec (+y up)"
    lo, hi = d.mesh.vertices.min(0), d.mesh.vertices.max(0)
    # cube of 0.1 at the origin and a sphere of r=0.05 at Blender z=0.3 (glTF y=0.3)
    assert np.allclose(lo, [-0.05, -0.05, -0.05], atol=1e-3) and np.allclose(hi, [0.05, 0.35, 0.05], atol=1e-3)
    # --blender PATH: the binary's command line (-b --factory-startup -P batch.py -- convert ...)
    fake = tmp_path / "blender"
    fake.write_text(f"#!/bin/sh\n[ \"$1 $2 $3\" = \"-b --factory-startup -P\" ] || exit 3\nscript=$4; shift 4\n"
                    f"exec {sys.executable} \"$script\" \"$@\"\n")
    fake.chmod(0o755)
    via_binary = load_model(fx["fbx"], blender=str(fake))
    assert np.allclose(via_binary.mesh.vertices, m.mesh.vertices)
    with pytest.raises(InputError, match="was not found"):
        load_model(fx["fbx"], blender=str(tmp_path / "no-blender-here"))
    bad = tmp_path / "broken.fbx"
    bad.write_bytes(b"Kaydara FBX Binary  \x00" + b"\x01" * 50)
    with pytest.raises(InputError, match="Blender could not convert it"):
        load_model(bad)


# --- metric scale ------------------------------------------------------------------------
def test_scale_declared_metres_kept():
    d = scale_mod.decide_scale(0.25, declared_unit="m")
    assert (d.factor, d.method, d.warnings) == (1.0, "declared-metres", [])


@pytest.mark.parametrize("raw,unit,factor", [(150.0, None, 1e-3), (25.0, None, 1e-2), (1500.0, "m", 1e-3), (0.0002, "m", 1e3)])
def test_scale_unit_guess_by_powers_of_ten(raw, unit, factor):
    d = scale_mod.decide_scale(raw, declared_unit=unit)
    assert d.method == "unit-guess" and d.factor == factor
    assert d.warnings and "guessed" in d.warnings[0]
    assert scale_mod.is_plausible(d.size_m)


def test_scale_category_prior_beats_normalized_objaverse_box():
    # an Objaverse mug normalized to a 2-unit box claims metres: the prior wins
    d = scale_mod.decide_scale(2.0, declared_unit="m", category="mug")
    assert d.method == "category-prior" and np.isclose(d.size_m, 0.12) and np.isclose(d.factor, 0.06)
    # a plausible mug keeps its metres, with the prior recorded
    d = scale_mod.decide_scale(0.1, declared_unit="m", category="Mug")
    assert d.method == "declared-metres" and d.factor == 1.0 and d.prior_m == 0.12


def test_scale_manual_override_wins():
    assert scale_mod.decide_scale(2.0, declared_unit="m", category="mug", factor=0.001).factor == 0.001
    d = scale_mod.decide_scale(2.0, size_m=0.5)
    assert d.method == "manual-size" and np.isclose(d.factor, 0.25)
    with pytest.raises(ValueError):
        scale_mod.decide_scale(0.0)


def test_vertices_used_by_no_face_are_dropped(tmp_path):
    """A stray vertex 1 m away must not move the box, the size or the diameter."""
    box = trimesh.creation.box((0.2, 0.1, 0.05))
    stray = trimesh.Trimesh(np.vstack([box.vertices, [[1.0, 0.0, 0.0]]]), box.faces, process=False)
    (tmp_path / "stray.glb").write_bytes(glb_bytes(stray))  # glTF keeps unreferenced vertices
    m = load_model(tmp_path / "stray.glb")
    assert m.counts["vertices"] == 8
    np.testing.assert_allclose(m.mesh.extents, (0.2, 0.1, 0.05))
    assert any("1 vertices used by no face removed" in w for w in m.warnings), m.warnings


def _uv_quad_obj(path, mtllib: str, materials: list[str]) -> None:
    """A two-triangle-per-material OBJ with UVs (one quad per material, side by side)."""
    lines = [f"mtllib {mtllib}", "vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1"]
    for k, name in enumerate(materials):
        x = float(k)
        lines += [f"v {x} 0 0", f"v {x + 1} 0 0", f"v {x + 1} 1 0", f"v {x} 1 0", f"usemtl {name}"]
        b = 4 * k
        lines += [f"f {b + 1}/1 {b + 2}/2 {b + 3}/3", f"f {b + 1}/1 {b + 3}/3 {b + 4}/4"]
    path.write_text("\n".join(lines) + "\n")


def test_obj_textures_resolve_relative_to_the_mtl_and_unloaded_ones_warn(tmp_path):
    """An asset-pack layout: the MTL in a sub-folder names ``../../../textures/red.png``
    (relative to the MTL, outside the model's folder) and a map with options beside it;
    both load with their pixels. A missing and an unreadable map are warnings naming the
    path looked at; the geometry stays."""
    from PIL import Image

    model_dir = tmp_path / "pack" / "models" / "duck"
    (model_dir / "mtl").mkdir(parents=True)
    (tmp_path / "pack" / "textures").mkdir()
    Image.new("RGB", (4, 4), (250, 10, 10)).save(tmp_path / "pack" / "textures" / "red.png")
    Image.new("RGB", (4, 4), (10, 240, 10)).save(model_dir / "mtl" / "green tex.png")
    (model_dir / "mtl" / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    (model_dir / "mtl" / "duck.mtl").write_text(
        "newmtl red\nKd 1 1 1\nmap_Kd ../../../textures/red.png\n"
        "newmtl green\nmap_Kd -s 1 1 1 -bm 0.5 green tex.png\n"
        "newmtl lost\nmap_Kd ..\\textures\\gone.png\n"
        "newmtl bad\nmap_Kd broken.png\n")
    _uv_quad_obj(model_dir / "duck.obj", "mtl/duck.mtl", ["red", "green", "lost", "bad"])
    m = load_model(model_dir / "duck.obj")
    assert m.counts["faces"] == 8 and m.counts["textures"] == 2
    colours = {}
    for part in m.parts:
        img = getattr(part.visual.material, "image", None)
        if img is not None:
            colours[part.visual.material.name] = np.asarray(img.convert("RGB"))[0, 0].tolist()
    assert colours == {"red": [250, 10, 10], "green": [10, 240, 10]}
    gone = (model_dir / "textures" / "gone.png")
    assert any(w.startswith("missing texture image") and str(gone) in w for w in m.warnings), m.warnings
    assert any(w.startswith("unreadable texture image 'broken.png'") and str(model_dir / "mtl" / "broken.png") in w
               for w in m.warnings), m.warnings
    assert len([w for w in m.warnings if "texture" in w]) == 2
    # a missing material library is a warning too, naming where it was looked for
    _uv_quad_obj(model_dir / "nolib.obj", "nowhere/x.mtl", ["red"])
    m = load_model(model_dir / "nolib.obj")
    assert any(w.startswith("missing material library 'nowhere/x.mtl'") and str(model_dir / "nowhere" / "x.mtl") in w
               for w in m.warnings)


def test_obj_texture_survives_ingest_into_the_model_glb(tmp_path):
    """The ``..`` texture reaches the catalog's textured GLB (re-read, pixel checked)."""
    from PIL import Image

    from pipeline.assets.catalog import Catalog
    from pipeline.assets.ingest import collect_sources, ingest

    (tmp_path / "src" / "obj" / "m").mkdir(parents=True)
    (tmp_path / "src" / "tex").mkdir()
    Image.new("RGB", (4, 4), (250, 10, 10)).save(tmp_path / "src" / "tex" / "red.png")
    (tmp_path / "src" / "obj" / "m" / "a.mtl").write_text("newmtl red\nmap_Kd ../../tex/red.png\n")
    _uv_quad_obj(tmp_path / "src" / "obj" / "a.obj", "m/a.mtl", ["red"])
    items, _ = collect_sources([tmp_path / "src" / "obj" / "a.obj"])
    report = ingest(items, tmp_path / "cat", workers=1)
    rec = Catalog.load(tmp_path / "cat").get(report.added[0])
    assert rec.counts["textures"] == 1 and not [w for w in rec.warnings if "texture" in w]
    scene = trimesh.load(str(tmp_path / "cat" / rec.files["glb"]), force="scene")
    (geom,) = scene.geometry.values()
    tex = geom.visual.material.baseColorTexture
    assert tex is not None and np.asarray(tex.convert("RGB"))[0, 0].tolist() == [250, 10, 10]


def test_gltf_image_uris_percent_decoded_relative_to_the_gltf(tmp_path):
    """A .gltf whose image URI is ``img/red%20tex.png`` loads that file; a missing and an
    unreadable image are warnings naming the decoded path; the geometry stays."""
    from PIL import Image

    box = trimesh.creation.box((0.1, 0.1, 0.1))
    files = trimesh.Scene(textured(box)).export(file_type="gltf")
    gltf = json.loads(files["model.gltf"])
    for name, data in files.items():
        if name != "model.gltf":
            (tmp_path / name).write_bytes(data)
    (tmp_path / "img").mkdir()
    Image.new("RGB", (4, 4), (250, 10, 10)).save(tmp_path / "img" / "red tex.png")
    gltf["images"] = [{"uri": "img/red%20tex.png"}]
    (tmp_path / "ok.gltf").write_text(json.dumps(gltf))
    m = load_model(tmp_path / "ok.gltf")
    assert m.counts["textures"] == 1 and not [w for w in m.warnings if "texture" in w], m.warnings
    img = m.parts[0].visual.material.baseColorTexture
    assert np.asarray(img.convert("RGB"))[0, 0].tolist() == [250, 10, 10]
    (tmp_path / "img" / "bad.png").write_bytes(b"not an image")
    for uri, problem, path in (("img/gone%21.png", "missing", tmp_path / "img" / "gone!.png"),
                               ("img/bad.png", "unreadable", tmp_path / "img" / "bad.png")):
        gltf["images"] = [{"uri": uri}]
        (tmp_path / "t.gltf").write_text(json.dumps(gltf))
        m = load_model(tmp_path / "t.gltf")
        assert m.counts["faces"] == 12
        assert any(w.startswith(f"{problem} texture image {uri!r}") and str(path) in w for w in m.warnings), m.warnings
