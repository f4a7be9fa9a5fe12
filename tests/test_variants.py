"""Texture variants of a catalog model (:mod:`pipeline.assets.variants`), checked on the
files they write: the variant GLB and BOP PLY are read back and their colours measured
against an independent reference (``colorsys`` per colour, the sRGB transfer function
written out here), their geometry against the source's, and the resume stamp of
:func:`ensure_variant` against what is on disk.

The source model is a two-part scene with node transforms (a checkerboard-textured box
and a cylinder with a plain PBR colour), as catalog GLBs of multi-part files are."""
from __future__ import annotations

import colorsys
import hashlib
import json
import os

import numpy as np
import pytest
import trimesh
from asset_fixtures import checker_image, textured, two_part_scene

from pipeline.assets.variants import (
    VARIANT_ID_STRIDE,
    ensure_variant,
    plan_variants,
    probe_colors,
    variant_files,
    variant_params,
    write_variant,
)
from pipeline.core.errors import InputError

RED, BLUE = (230, 40, 40), (40, 40, 230)
KNOB_LINEAR = np.array([200, 20, 20]) / 255.0  # the cylinder's baseColorFactor (glTF: linear)
HSV_HALF_TURN = {"hue_shift": 0.5, "sat_scale": 1.0, "sat_add": 0.0, "val_scale": 1.0}


def _to_srgb(c):
    """IEC 61966-2-1 encoding of linear ``c`` in [0, 1]."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _hsv_reference(rgb, p):
    """One sRGB colour through the ``hsv`` recolouring, by colorsys."""
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    return np.array(colorsys.hsv_to_rgb((h + p["hue_shift"]) % 1.0, min(max(s * p["sat_scale"] + p["sat_add"], 0), 1),
                                        min(max(v * p["val_scale"], 0), 1)))


@pytest.fixture
def source(tmp_path):
    scene, world = two_part_scene()
    path = tmp_path / "model.glb"
    path.write_bytes(scene.export(file_type="glb"))
    return path, world


def _parts(glb):
    """name → geometry of a GLB (as written, node transforms not applied)."""
    return dict(trimesh.load_scene(str(glb), process=False).geometry)


def _texels(geom) -> np.ndarray:
    return np.asarray(geom.visual.material.baseColorTexture.convert("RGB"), dtype=np.int64).reshape(-1, 3)


def test_probe_colors_are_the_texels_and_the_plain_parts_colour(source):
    path, _ = source
    probe = probe_colors(path, size=16)  # the checkerboard's own size: texels unresampled
    assert probe.shape == (16 * 16 + 1, 3)
    texels = np.rint(probe[:-1] * 255).astype(int)
    assert {tuple(t) for t in texels} == {RED, BLUE} and (texels == RED).all(axis=1).sum() == 128
    np.testing.assert_allclose(probe[-1], _to_srgb(KNOB_LINEAR), atol=1 / 255)
    broken = path.with_name("broken.glb")
    broken.write_bytes(b"glTF not really")
    with pytest.raises(InputError, match="broken.glb"):
        probe_colors(broken)


def test_hsv_variant_recolours_every_texel_and_keeps_the_geometry(source, tmp_path):
    path, world = source
    glb, ply = tmp_path / "v.glb", tmp_path / "v.ply"
    write_variant(path, "hsv", HSV_HALF_TURN, glb, ply)
    src, out = _parts(path), _parts(glb)
    assert sorted(out) == sorted(src)
    for name in src:  # same vertices, faces and UVs
        np.testing.assert_array_equal(out[name].vertices, src[name].vertices)
        np.testing.assert_array_equal(out[name].faces, src[name].faces)
    np.testing.assert_array_equal(out["body"].visual.uv, src["body"].visual.uv)
    # every texel recoloured by itself: red -> cyan, blue -> yellow (a half turn of hue)
    want = {c: tuple(np.rint(_hsv_reference(np.array(c) / 255, HSV_HALF_TURN) * 255).astype(int)) for c in (RED, BLUE)}
    assert want == {RED: (40, 230, 230), BLUE: (230, 230, 40)}
    before, after = _texels(src["body"]), _texels(out["body"])
    for c, w in want.items():
        at = (before == c).all(axis=1)
        assert at.sum() == 128 and np.abs(after[at] - w).max() <= 1
    # the plain part: its base colour factor recoloured in sRGB, stored linear
    knob = np.asarray(out["knob"].visual.material.baseColorFactor, dtype=np.float64)[:3] / 255
    np.testing.assert_allclose(_to_srgb(knob), _hsv_reference(_to_srgb(KNOB_LINEAR), HSV_HALF_TURN), atol=2 / 255)
    # the BOP PLY: the world vertices (node transforms applied) in mm, coloured as the GLB
    model = trimesh.load(str(ply), process=False)
    np.testing.assert_allclose(model.vertices, np.concatenate(world) * 1000.0, atol=1e-3)
    colours = np.asarray(model.visual.vertex_colors, dtype=np.int64)[:, :3]
    n_body = len(world[0])
    body_ok = [min(np.abs(c - np.array(w)).max() for w in want.values()) <= 2 for c in colours[:n_body]]
    assert all(body_ok)
    np.testing.assert_allclose(colours[n_body:] / 255, np.tile(_to_srgb(knob), (len(world[1]), 1)), atol=1.5 / 255)


def test_original_variant_is_the_model_unchanged(source, tmp_path):
    path, world = source
    write_variant(path, None, {}, tmp_path / "o.glb", tmp_path / "o.ply")
    src, out = _parts(path), _parts(tmp_path / "o.glb")
    np.testing.assert_array_equal(_texels(out["body"]), _texels(src["body"]))
    np.testing.assert_array_equal(out["knob"].visual.material.baseColorFactor, src["knob"].visual.material.baseColorFactor)
    colours = np.asarray(trimesh.load(str(tmp_path / "o.ply"), process=False).visual.vertex_colors)[:, :3]
    assert {tuple(c) for c in colours[:len(world[0])]} <= {RED, BLUE}


def test_baked_variant_keeps_every_triangle_where_it_was(source, tmp_path):
    path, world = source
    params = {**variant_params("baked", np.random.default_rng(3), 0.12), "texture_size": 64}
    write_variant(path, "baked", params, tmp_path / "b.glb", tmp_path / "b.ply")
    (baked,) = _parts(tmp_path / "b.glb").values()  # one part, a new texture
    image = np.asarray(baked.visual.material.baseColorTexture.convert("RGB"))
    assert image.shape == (64, 64, 3) and len(np.unique(image.reshape(-1, 3), axis=0)) > 2

    def triangles(vertices, faces):
        t = np.round(np.asarray(vertices)[np.asarray(faces)] * 1e6).astype(np.int64)  # (F, 3, 3) µm
        return sorted(map(lambda tri: tuple(tri.reshape(-1)), t))

    src_faces = [np.asarray(p.faces) for p in _parts(path).values()]
    want = triangles(np.concatenate(world), np.concatenate([src_faces[0], src_faces[1] + len(world[0])]))
    assert triangles(baked.vertices, baked.faces) == want


def test_ensure_variant_writes_once_and_again_only_when_its_inputs_change(source, tmp_path):
    path, _ = source
    root = tmp_path / "variants"
    record = {"variant": 1, "obj_id": 3 + VARIANT_ID_STRIDE, "kind": "hsv", "params": HSV_HALF_TURN}
    glb, ply = ensure_variant(path, record, root)
    assert (glb, ply) == variant_files(root, 10003) and glb.name == "obj_010003.glb"
    stamp = json.loads(glb.with_suffix(".json").read_text())
    assert stamp["source_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert stamp["kind"] == "hsv" and stamp["params"] == HSV_HALF_TURN and stamp["variant"] == 1

    def age(*files):  # an old mtime: a rewrite would renew it
        for f in files:
            os.utime(f, ns=(10**18, 10**18))

    age(glb, ply)
    ensure_variant(path, record, root)  # same inputs: nothing written
    assert glb.stat().st_mtime_ns == ply.stat().st_mtime_ns == 10**18
    # other parameters: rewritten with them
    record2 = {**record, "params": {**HSV_HALF_TURN, "hue_shift": 0.25}}
    ensure_variant(path, record2, root)
    assert glb.stat().st_mtime_ns != 10**18
    body = _parts(glb)["body"]
    red_at = (_texels(_parts(path)["body"]) == RED).all(axis=1)
    want = np.rint(_hsv_reference(np.array(RED) / 255, record2["params"]) * 255)
    assert np.abs(_texels(body)[red_at] - want).max() <= 1
    # the source changed (same path, other texture): rewritten from the new source
    scene, _ = two_part_scene()
    scene.geometry["body"] = textured(scene.geometry["body"], image=checker_image(colors=((20, 200, 20), BLUE)))
    path.write_bytes(scene.export(file_type="glb"))
    age(glb, ply)
    ensure_variant(path, record2, root)
    assert glb.stat().st_mtime_ns != 10**18
    green = np.rint(_hsv_reference(np.array([20, 200, 20]) / 255, record2["params"]) * 255)
    assert (np.abs(_texels(_parts(glb)["body"]) - green).max(axis=1) <= 1).sum() == 128
    # a damaged stamp is not trusted: the files are made again
    glb.with_suffix(".json").write_text("{")
    age(glb, ply)
    ensure_variant(path, record2, root)
    assert glb.stat().st_mtime_ns != 10**18 and json.loads(glb.with_suffix(".json").read_text())["variant"] == 1


def test_planned_variants_look_different_when_written(source, tmp_path):
    path, _ = source
    probe = probe_colors(path)
    kinds = ["hsv", "palette", "tint", "baked"]

    def rng_for(v):
        return np.random.default_rng([7, v])

    # 0.3: further apart than most first draws are (seed 7: 0.17), so redraws are needed
    recs = plan_variants(3, 5, kinds, rng_for, probe=probe, min_difference=0.3, diameter=0.12, texture_size=64)
    assert [r["variant"] for r in recs] == [0, 1, 2, 3, 4, 5]
    assert [r["obj_id"] for r in recs] == [3 + v * VARIANT_ID_STRIDE for v in range(6)]
    assert [r["kind"] for r in recs] == [None, "hsv", "palette", "tint", "baked", "hsv"]
    assert recs[4]["params"]["texture_size"] == 64
    again = plan_variants(3, 5, kinds, rng_for, probe=probe, min_difference=0.3, diameter=0.12, texture_size=64)
    assert json.dumps(again) == json.dumps(recs)
    # numbered on from first_variant, kinds cycling from the first again
    more = plan_variants(3, 2, kinds, rng_for, probe=probe, first_variant=6)
    assert [(r["variant"], r["kind"]) for r in more] == [(0, None), (6, "hsv"), (7, "palette")]
    # the recoloured variants, written and measured: mean colours apart from the
    # original's and from each other's (some sRGB channel by >= 0.3, less rounding)
    means = [probe.mean(axis=0)]
    for r in recs:
        if r["kind"] in ("hsv", "palette", "tint"):
            glb, _ = ensure_variant(path, r, tmp_path / "pool")
            means.append(probe_colors(glb).mean(axis=0))
    assert len(means) == 5
    gaps = [np.abs(a - b).max() for i, a in enumerate(means) for b in means[i + 1:]]
    assert min(gaps) >= 0.3 - 2 / 255, gaps
    # without a probe nothing is redrawn: each variant's first draw
    plain = plan_variants(3, 3, kinds, rng_for)
    assert [r["params"] for r in plain] == [{}, *(variant_params(k, rng_for(v)) for v, k in zip((1, 2, 3), kinds))]
