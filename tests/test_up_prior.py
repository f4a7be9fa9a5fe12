"""Category priors for up: which extent is usually vertical (bottles are tall), from the
size-prior table or from the category's reviewed members, used where the file declares
no up; proposals that lay a usually-tall category down, or overrule a declared up, carry
a warning and a low confidence."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from heldout_categories import canonical_base, heldout_item, make_member, up_is_right
from heldout_meshes import pybullet_data_path

from pipeline.assets import scale
from pipeline.assets.canonicalize import LOW_UP_CONFIDENCE, PRIOR_UP_CONFIDENCE, propose_canonical
from pipeline.assets.catalog import Catalog
from pipeline.assets.edits import annotate_record
from pipeline.cli import main as poseforge
from pipeline.core.symmetry import axis_rotation

TALL = scale.VerticalPrior("tall", "the test's prior")


def carton(rng, size=(0.07, 0.2, 0.07), noise=0.002) -> trimesh.Trimesh:
    """A milk carton (y up in its own frame): a subdivided box with a gable top, jittered."""
    box = trimesh.creation.box(extents=size).subdivide().subdivide()
    v = box.vertices.copy()
    top = v[:, 1] > size[1] / 2 - 1e-9
    v[top, 1] += 0.03 * (1.0 - 2.0 * np.abs(v[top, 0]) / size[0])  # the gable ridge along z
    v += rng.normal(scale=noise, size=v.shape)
    return trimesh.Trimesh(v, box.faces, process=False)


def lying(mesh: trimesh.Trimesh, rng) -> tuple[trimesh.Trimesh, np.ndarray]:
    """``mesh`` laid on its side and turned about the vertical at random; returns it and
    its true up in the new axes."""
    R = axis_rotation("y", rng.uniform(0, 2 * np.pi)) @ axis_rotation("z", np.pi / 2)
    return trimesh.Trimesh(mesh.vertices @ R.T, mesh.faces, process=False), R @ np.array([0.0, 1.0, 0.0])


def test_vertical_priors_from_the_table_and_from_reviewed_members():
    assert scale.category_vertical("Bottle") == "tall" and scale.category_vertical("wine bottle") == "tall"
    assert scale.category_vertical("plate") == "flat" and scale.category_vertical("mug") is None
    assert scale.vertical_of_sizes([(0.1, 0.3, 0.1), (0.08, 0.25, 0.09)]) == "tall"
    assert scale.vertical_of_sizes([(0.3, 0.02, 0.3)]) == "flat"
    assert scale.vertical_of_sizes([(0.1, 0.3, 0.1), (0.3, 0.1, 0.1)]) is None  # they disagree
    assert scale.vertical_of_sizes([]) is None
    p = scale.vertical_prior("widget", [(0.1, 0.3, 0.1)])
    assert p == scale.VerticalPrior("tall", "1 reviewed widget model")
    # members beat the table; members that disagree leave it to the table
    assert scale.vertical_prior("plate", [(0.1, 0.3, 0.1)] * 3).role == "tall"
    assert scale.vertical_prior("plate", [(0.1, 0.3, 0.1), (0.3, 0.1, 0.1)]).by == "the plate category's prior"
    assert scale.vertical_prior(None) is None and scale.vertical_prior("widget") is None
    with pytest.raises(ValueError):
        scale.VerticalPrior("sideways", "x")


def test_a_lying_carton_stands_with_the_prior():
    rng = np.random.default_rng(0)
    for _ in range(3):
        mesh, true_up = lying(carton(rng), rng)
        plain = propose_canonical(mesh)
        assert not up_is_right(plain.up_source, true_up, "none")  # stability lays it on its side
        prop = propose_canonical(mesh, up_prior=TALL)
        assert up_is_right(prop.up_source, true_up, "none"), prop.scores["up_reason"]
        sc = prop.scores
        assert sc["up_origin"] == "category-prior" and sc["up_confidence"] == PRIOR_UP_CONFIDENCE
        assert "the test's prior" in sc["up_reason"] and sc["up_prior"] == TALL.to_dict()
        assert not any("lies down" in w for w in prop.warnings)
        # the canonical model really stands: its height is its longest extent
        v = mesh.vertices @ prop.T[:3, :3].T
        assert np.argmax(np.ptp(v, axis=0)) == 1


def test_a_declared_up_that_lays_a_tall_category_down_is_flagged():
    """A glTF that declares +y up but lies on its side: the declared up is a resting pose,
    so it is kept, with a warning and a low confidence."""
    rng = np.random.default_rng(1)
    mesh, _ = lying(carton(rng, noise=0.0), rng)
    declared = np.array([0.0, 1.0, 0.0])
    prop = propose_canonical(mesh, declared_up=declared, up_prior=TALL)
    assert prop.scores["up_origin"] == "declared" and prop.up_source @ declared > 0.99
    assert any(w.startswith("usually tall") and "lies down" in w for w in prop.warnings)
    assert prop.scores["up_confidence"] <= LOW_UP_CONFIDENCE
    without = propose_canonical(mesh, declared_up=declared)
    assert without.scores["up_confidence"] >= 0.75  # only the prior knows it lies down


def test_an_overruled_declared_up_has_a_low_confidence():
    """A cone standing on its tip as declared: it would topple, stability overrules it."""
    cone = trimesh.creation.cone(radius=0.05, height=0.15, sections=48)  # tip at +z
    R = axis_rotation("x", np.pi / 2)  # tip towards -y: declared +y up stands it on its tip
    mesh = trimesh.Trimesh(cone.vertices @ R.T, cone.faces, process=False)
    prop = propose_canonical(mesh, declared_up=np.array([0.0, 1.0, 0.0]))
    assert prop.scores["up_origin"] == "stability"
    assert any("not a resting pose" in w for w in prop.warnings)
    assert prop.scores["up_confidence"] <= LOW_UP_CONFIDENCE


@pytest.mark.skipif(pybullet_data_path() is None, reason="needs pybullet (test extra) for pybullet_data")
def test_held_out_dominoes_stand_with_the_prior(tmp_path):
    """pybullet_data's domino, stretched, tapered and turned at random (no declared up):
    stability lays every one flat; with the prior they stand on end."""
    item = heldout_item("domino")
    base = canonical_base(item, tmp_path)
    rng = np.random.default_rng(5)
    plain = prior = 0
    for _ in range(4):
        m = make_member(base, rng)
        true_up = m.R_true.T @ np.array([0.0, 1.0, 0.0])
        plain += up_is_right(propose_canonical(m.mesh).up_source, true_up, item.symmetry)
        prior += up_is_right(propose_canonical(m.mesh, up_prior=TALL).up_source, true_up, item.symmetry)
    assert (plain, prior) == (0, 4)


def test_ingest_takes_the_prior_from_reviewed_members(tmp_path):
    """A category with no table entry: once a person has reviewed one standing member, the
    next lying member ingested stands, and its record says why."""
    rng = np.random.default_rng(2)
    src = tmp_path / "src"
    src.mkdir()
    first, _ = lying(carton(rng), rng)
    first.export(src / "carton_a.obj")
    cats = {"carton_a": "juice_pack", "carton_b": "juice_pack"}
    (src / "cats.json").write_text(json.dumps(cats))
    root = tmp_path / "catalog"
    assert poseforge(["ingest", str(src / "carton_a.obj"), "--catalog", str(root), "--categories",
                      str(src / "cats.json"), "--workers", "1", "-q"]) == 0
    rec = next(iter(Catalog.load(root)))
    assert rec.orientation["up_source"] == "stability" and np.argmax(rec.size) != 1  # lies on its side
    # the reviewer stands it up: its longest extent becomes up
    axis = "xyz"[int(np.argmax(rec.size))]
    annotate_record(root, rec.id, up=axis)
    assert np.argmax(Catalog.load(root).get(rec.id).size) == 1
    second, true_up = lying(carton(rng), rng)
    second.export(src / "carton_b.obj")
    assert poseforge(["ingest", str(src / "carton_b.obj"), "--catalog", str(root), "--categories",
                      str(src / "cats.json"), "--workers", "1", "-q"]) == 0
    new = next(r for r in Catalog.load(root) if r.id != rec.id)
    o = new.orientation
    assert o["up_source"] == "category-prior" and "1 reviewed juice_pack model" in o["up_reason"]
    assert np.argmax(new.size) == 1
