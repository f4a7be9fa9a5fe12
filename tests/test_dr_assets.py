"""The inputs of `render dr` without Blender: baked procedural textures (texels against
the pattern evaluated on the surface), vertex colours baked to textures, external
variants aligned (recovered similarity against the one applied) and shape-checked,
BOP model folders, CC-Textures folders, and the variant id scheme."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from asset_fixtures import similarity, textured
from dr_fixtures import (
    make_bop_models,
    make_dr_catalog,
    make_external_variants,
    make_texture_library,
)

from pipeline.assets.bop_models import ensure_distractor_glb, load_bop_model, scan_bop_models
from pipeline.assets.pbr_textures import scan_texture_library
from pipeline.assets.texture_bake import (
    bake_pattern,
    bake_vertex_colors,
    draw_pattern_params,
    evaluate_pattern,
    label_centres,
    rasterize_uv,
    unwrap,
    uvs_usable,
)
from pipeline.assets.variant_import import align_similarity, check_external_variant
from pipeline.core.errors import InputError
from pipeline.geometry.spec_geometry import load_canonical_mesh


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    return make_dr_catalog(tmp_path_factory.mktemp("dr_assets") / "catalog")


def _texel_colours(mesh, pts_uv):
    """Nearest-texel colours (sRGB [0, 1]) of a textured mesh at ``pts_uv (n, 2)``."""
    img = np.asarray(mesh.visual.material.baseColorTexture.convert("RGB"), dtype=np.float64) / 255
    h, w = img.shape[:2]
    col = np.clip(np.floor(pts_uv[:, 0] * w).astype(int), 0, w - 1)
    row = np.clip(np.floor((1 - pts_uv[:, 1]) * h).astype(int), 0, h - 1)
    return img[row, col]


def test_rasterizer_covers_each_triangle_by_its_uv_area():
    uv = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.9], [0.9, 0.9]])
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    face_of, bary, cov = rasterize_uv(uv, faces, 100)
    # each triangle covers 0.32 of the unit square: 3200 texel centres (± its edge)
    for f in (0, 1):
        assert abs((face_of == f).sum() - 3200) < 100
    assert cov.max() == 1 + (cov > 1).any() and (cov > 1).sum() < 100  # only the shared diagonal
    np.testing.assert_allclose(bary[face_of >= 0].sum(axis=1), 1.0, atol=1e-9)
    # overlapping (mirrored, stacked) charts are not usable; an xatlas unwrap is
    box = trimesh.creation.box(extents=(0.09, 0.06, 0.05))
    planar = textured(box).visual.uv
    assert not uvs_usable(planar, box.faces)
    vmap, new_faces, new_uv = unwrap(box.vertices, box.faces)
    assert uvs_usable(new_uv, new_faces)
    np.testing.assert_allclose(box.vertices[vmap][new_faces], box.vertices[box.faces])  # triangles kept


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_baked_texture_is_the_pattern_on_the_surface(seed):
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    params = draw_pattern_params(np.random.default_rng(seed), 0.1)
    params["labels"] = params["labels"][:1]
    baked = bake_pattern(mesh, params, size=256)
    np.testing.assert_allclose(baked.vertices[baked.faces], mesh.vertices[mesh.faces])  # geometry unchanged
    # texels against the pattern evaluated independently at surface points (face centroids,
    # far from chart edges and pattern discontinuities on average)
    bary = np.array([1 / 3, 1 / 3, 1 / 3])
    pts = np.einsum("k,nkd->nd", bary, baked.vertices[baked.faces])
    uv = np.einsum("k,nkd->nd", bary, baked.visual.uv[baked.faces])
    want, _ = evaluate_pattern(pts, baked.face_normals, params, label_centres(baked.vertices, params))
    got = _texel_colours(baked, uv)
    err = np.abs(got - want).max(axis=1)
    assert np.median(err) < 0.02 and np.mean(err < 0.05) > 0.9, (params["pattern"], np.median(err))
    # the pattern varies: not a flat colour
    assert np.ptp(got, axis=0).max() > 0.1
    rough = np.asarray(baked.visual.material.metallicRoughnessTexture.convert("RGB"))[..., 1]
    assert rough.max() > rough.min()


def test_vertex_colours_baked_to_a_texture():
    mesh = trimesh.creation.box(extents=(0.06, 0.04, 0.03))
    colours = np.where(mesh.vertices[:, :1] > 0, [[250, 10, 10, 255]], [[10, 10, 250, 255]]).astype(np.uint8)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=colours)
    baked = bake_vertex_colors(mesh, size=128)
    # at the centroids of faces whose corners share one colour, the texture has that colour
    corner = np.asarray(mesh.visual.vertex_colors)[mesh.faces][:, :, :3].astype(np.float64) / 255
    same = np.all(np.ptp(corner, axis=1) == 0, axis=1)
    uv = baked.visual.uv[baked.faces].mean(axis=1)
    np.testing.assert_allclose(_texel_colours(baked, uv)[same], corner[same, 0], atol=0.03)


def test_external_variants_aligned_and_wrong_shapes_rejected(catalog, tmp_path):
    ok, bad, transforms = make_external_variants(tmp_path / "ext", catalog, rid="crate")
    ref = load_canonical_mesh(str(catalog.glb_path("crate")))
    diameter = catalog.records["crate"].diameter
    for path, T in zip(ok, transforms, strict=True):
        r = check_external_variant(path, ref, diameter)
        assert r.accepted and r.error is not None and r.error.relative < 0.01, r
        assert r.error.relative == pytest.approx(r.error.p95_m / diameter) and r.reason is None
        assert r.scale == pytest.approx(1.0 / np.cbrt(np.linalg.det(T[:3, :3])), rel=0.01)
        assert list(r.to_dict()["error"]) == ["p95_m", "mean_m", "max_m", "relative"]  # the JSON of variant records
    r = check_external_variant(bad, ref, diameter)
    assert not r.accepted and "not the same shape" in r.reason and r.error.relative > 0.05
    broken = tmp_path / "ext" / "crate" / "broken.glb"
    broken.write_bytes(b"not a glb")
    r = check_external_variant(broken, ref, diameter)
    assert not r.accepted and "broken.glb" in r.reason
    assert r.to_dict() == {"path": str(broken), "accepted": False, "T_canonical_variant": None, "scale": None,
                           "error": None, "reason": r.reason}


def test_alignment_recovers_the_similarity_of_an_asymmetric_model(catalog):
    ref = load_canonical_mesh(str(catalog.glb_path("lpart")))  # no rotational symmetry
    T = similarity(((0.3, -1.0, 0.4), 2.1), scale=3.0, t=(0.5, -0.1, 0.2))
    moved = ref.copy()
    moved.apply_transform(T)
    T_est, _ = align_similarity(moved, ref)
    # T_est maps the moved copy back: T_est @ T is the identity (within sampling error)
    np.testing.assert_allclose(T_est @ T, np.eye(4), atol=0.01)


def test_bop_models_folder(tmp_path):
    root = make_bop_models(tmp_path / "models")
    models, problems = scan_bop_models(root)
    assert [m.obj_id for m in models] == [1, 2]
    assert len(problems) == 1 and "obj_000003.ply" in problems[0]["path"]
    info = json.loads((root / "models_info.json").read_text())
    for m in models:
        assert m.diameter_m == pytest.approx(info[str(m.obj_id)]["diameter"] / 1000.0)
        mesh = load_bop_model(m.ply)
        ext = np.array([info[str(m.obj_id)][k] for k in ("size_x", "size_y", "size_z")]) / 1000.0
        np.testing.assert_allclose(mesh.extents, ext, atol=1e-6)  # mm → m, own metric size
        np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-9)  # bbox centre at the origin
        tex = np.asarray(mesh.visual.material.baseColorTexture.convert("RGB"))
        if m.obj_id == 1:  # the PLY's own texture file, yellow with dark stripes
            assert tex.reshape(-1, 3).max(axis=0).tolist() == [230, 200, 20]
        else:  # vertex colours baked: both colours present
            flat = tex.reshape(-1, 3).astype(int)
            assert (np.abs(flat - [200, 30, 200]).max(axis=1) < 10).any()
            assert (np.abs(flat - [30, 200, 200]).max(axis=1) < 10).any()
        glb = ensure_distractor_glb(m, tmp_path / "glb")
        again = load_canonical_mesh(str(glb))
        np.testing.assert_allclose(again.extents, ext, atol=1e-6)
        mtime = glb.stat().st_mtime_ns
        assert ensure_distractor_glb(m, tmp_path / "glb") == glb and glb.stat().st_mtime_ns == mtime  # cached
    (root / "models_info.json").write_text("{")
    with pytest.raises(InputError, match="models_info.json"):
        scan_bop_models(root)


def test_texture_library_layout(tmp_path):
    root = make_texture_library(tmp_path / "cc")
    mats, problems = scan_texture_library(root)
    assert [m.name for m in mats] == ["Bricks001", "Planks002"]
    bricks, planks = mats
    assert bricks.normal.endswith("Bricks001_1K_NormalGL.png") and bricks.normal_convention == "GL"
    assert bricks.displacement.endswith("_Displacement.png") and bricks.ao.endswith("_AmbientOcclusion.png")
    assert planks.normal_convention == "DX" and planks.color.endswith(".jpg") and planks.ao is None
    assert problems == [{"path": str(root / "Broken003"), "reason": "missing *_Roughness image(s)"}]
    empty = tmp_path / "empty"
    (empty / "Nothing").mkdir(parents=True)
    with pytest.raises(InputError, match="no usable PBR material set"):
        scan_texture_library(empty)
    with pytest.raises(InputError, match="not found"):
        scan_texture_library(tmp_path / "nosuch")
