"""Reviewing a whole category in the Blender UI (headless, the bpy wheel): one exemplar
fixed by hand, "align category", a look at the least confident models, "accept all in
category" — and how many operator calls that takes for 15 models, against reviewing each
model by hand.

The category: 15 members of pybullet_data's duck (held out), each stretched and tapered
(``heldout_categories.py``), stored the way an automatic proposal leaves them when it
gets the axes but not their roles: turned by a random rotation of the cube other than
the identity (every frame is wrong), plus a few degrees. Every operator call is counted; every frame is judged against the exemplar's.
"""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
import trimesh
from heldout_categories import canonical_base, deform, heldout_item
from heldout_meshes import pybullet_data_path

from pipeline.assets import align
from pipeline.assets.catalog import Catalog, CatalogRecord
from pipeline.assets.export import extents_and_diameter, write_model_files
from pipeline.core.frames import make_similarity, similarity_scale
from pipeline.core.symmetry import axis_rotation

pytestmark = [pytest.mark.blender,
              pytest.mark.skipif(pybullet_data_path() is None, reason="needs pybullet (test extra) for pybullet_data")]

N_MODELS = 15
#: The person's quarter turns: (axis, degrees) of the rotate operator.
TURNS = [(a, d) for a in "xyz" for d in (90.0, -90.0)]


def rotation_of(record) -> np.ndarray:
    return record.T[:3, :3] / similarity_scale(record.T)


def turns_to(R: np.ndarray) -> list[tuple[str, float]]:
    """The shortest list of rotate-operator turns whose product is the cube rotation
    nearest ``R (3, 3)`` (what a person finds by looking: at most three)."""
    target = min(align.cube_rotations(), key=lambda G: -np.trace(G @ R.T))
    quarter = {t: np.round(axis_rotation(t[0], np.radians(t[1]))) for t in TURNS}
    frontier = [([], np.eye(3))]
    for _ in range(4):
        for steps, M in frontier:
            if np.allclose(M, target):
                return steps
        frontier = [(steps + [t], quarter[t] @ M) for steps, M in frontier for t in TURNS]
    raise AssertionError("every rotation of the cube is at most three quarter turns")


@pytest.fixture(scope="module")
def duck_catalog(tmp_path_factory):
    base = canonical_base(heldout_item("duck"), tmp_path_factory.mktemp("duck"))
    rng = np.random.default_rng(4)
    root = tmp_path_factory.mktemp("cat") / "catalog"
    cat = Catalog(root)
    cube = align.cube_rotations()
    for k in range(N_MODELS):
        member = deform(base, rng)  # in its true canonical frame
        small = axis_rotation(rng.normal(size=3), np.radians(rng.uniform(0.0, 4.0)))
        R = cube[1 + rng.integers(len(cube) - 1)] @ small  # the (wrong) frame an automatic proposal left
        v = member.vertices @ R.T
        v -= 0.5 * (v.min(axis=0) + v.max(axis=0))
        mesh = trimesh.Trimesh(v, member.faces, process=False)
        rid = f"duck-{k:02d}"
        files = write_model_files(cat.model_dir(rid), [mesh])
        ext, diameter = extents_and_diameter(v)
        cat.records[rid] = CatalogRecord(
            id=rid, obj_id=k + 1, source_path=f"/src/{rid}.obj", source_sha256=f"{k + 1:064x}",
            T_canonical=make_similarity(R).tolist(), size=[float(e) for e in ext], diameter=float(diameter),
            category="duck", files=files,
            orientation={"up_source": "stability", "up_confidence": float(rng.uniform(0.2, 0.9)),
                         "forward_confidence": 0.3, "forward_sign_guess": True})
    cat.save()
    return root


@pytest.fixture(scope="module")
def addon(tmp_path_factory):
    import bpy

    import blender_addon

    os.environ["POSEFORGE_USER_DIR"] = str(tmp_path_factory.mktemp("user"))
    if not hasattr(bpy.types.Scene, "poseforge"):
        blender_addon.register()
    yield bpy
    if hasattr(bpy.types.Scene, "poseforge"):
        blender_addon.unregister()
    os.environ.pop("POSEFORGE_USER_DIR", None)


class Ops:
    """Calls poseforge operators, counting them."""

    def __init__(self, bpy):
        self.bpy, self.calls = bpy, []

    def __call__(self, name, **props):
        self.calls.append(name)
        assert getattr(self.bpy.ops.poseforge, name)(**props) == {"FINISHED"}, name


def test_review_a_category_of_15_by_operator_calls(addon, duck_catalog, tmp_path, capsys):
    bpy = addon
    from blender_addon.ui import state

    root = tmp_path / "catalog"
    shutil.copytree(duck_catalog, root)
    ops = Ops(bpy)
    props = bpy.context.scene.poseforge
    props.catalog_root, props.filter_category, props.filter_unreviewed, props.filter_warning = str(root), "duck", False, ""
    ops("open_catalog")
    session = state.get_session(bpy.context.scene)
    assert len(session.order) == N_MODELS
    # 1. the person fixes the first model (the least confident) by eye: quarter turns, save
    exemplar = session.current_id
    for axis, angle in turns_to(rotation_of(session.current).T):
        ops("rotate", axis=axis, angle=angle)
    ops("save")
    R_ex = rotation_of(Catalog.load(root).get(exemplar))
    assert align.rotation_angle_deg(R_ex) < 5.0  # within the few degrees the turns cannot fix
    # 2. the rest of the category follows it
    ops("align_category")
    assert session.current_id != exemplar  # the walk starts again, least confident first
    # 3. the person looks at the models the alignment is unsure of, fixing any that are wrong
    looked, fixed, seen = 0, 0, set()
    while session.current is not None and session.current_id not in seen and not align.is_exemplar(session.current) \
            and float(session.current.orientation.get("up_confidence", 1.0)) < align.LOW_CONFIDENCE:
        seen.add(session.current_id)
        looked += 1
        R = rotation_of(session.current)
        if align.angle_mod_symmetry(R, R_ex, "none") > 10.0:
            for axis, angle in turns_to(R_ex @ R.T):
                ops("rotate", axis=axis, angle=angle)
            ops("save", and_next=True)
            fixed += 1
        else:
            ops("step", offset=1)
    # 4. everything else is accepted as shown
    ops("accept_category")
    cat = Catalog.load(root)
    records = [r for r in cat if r.category == "duck"]
    assert all(r.provenance["pose"] == "manual" for r in records)  # all reviewed by the person
    errors = [align.angle_mod_symmetry(rotation_of(r), R_ex, "none") for r in records]
    assert max(errors) < 10.0, errors
    # by hand, model by model: open, then per model its quarter turns and "save & next"
    by_hand = 1 + sum(len(turns_to(rotation_of(r).T)) + 1 for r in Catalog.load(duck_catalog))
    n = len(ops.calls)
    with capsys.disabled():
        print(f"\nreview of {N_MODELS} ducks: {n} operator calls ({', '.join(ops.calls)}); "
              f"{looked} looked at, {fixed} fixed; by hand: {by_hand}")
    assert n <= by_hand / 2, (n, by_hand)


def test_same_frame_as_the_exemplar(addon, duck_catalog, tmp_path):
    bpy = addon
    from blender_addon.ui import state
    from pipeline.assets.edits import EditProvenance, apply_edit

    root = tmp_path / "catalog"
    shutil.copytree(duck_catalog, root)
    ex = "duck-00"
    R0 = rotation_of(Catalog.load(root).get(ex))
    G = min(align.cube_rotations(), key=lambda C: -np.trace(C @ R0))  # nearest to R0^T
    apply_edit(root, ex, make_similarity(G), provenance=EditProvenance(request={"delta": G.tolist()}), confirm_pose=True)
    R_ex = rotation_of(Catalog.load(root).get(ex))
    props = bpy.context.scene.poseforge
    props.catalog_root, props.filter_category, props.filter_unreviewed = str(root), "duck", True
    assert bpy.ops.poseforge.open_catalog() == {"FINISHED"}
    session = state.get_session(bpy.context.scene)
    rid = session.current_id
    assert rid != ex
    assert bpy.ops.poseforge.same_as_exemplar() == {"FINISHED"}
    edit = session.pending[rid]
    obj = state.review_object(bpy.context.scene)
    assert np.allclose(state.object_delta(obj), edit.delta, atol=1e-5)  # shown in the viewport
    assert Catalog.load(root).get(rid).provenance["pose"] == "auto"  # nothing saved yet
    assert bpy.ops.poseforge.save() == {"FINISHED"}
    rec = Catalog.load(root).get(rid)
    assert rec.provenance["pose"] == "manual" and rec.symmetry == Catalog.load(root).get(ex).symmetry
    assert align.angle_mod_symmetry(rotation_of(rec), R_ex, "none") < 10.0
    # a category with no other reviewed member: one line, nothing changed
    props.filter_category = ""
    cat = Catalog.load(root)
    cat.get(rid).category = "lonely"
    cat.save()
    session.reload(rid)
    with pytest.raises(RuntimeError, match="no other reviewed member"):
        bpy.ops.poseforge.same_as_exemplar()
