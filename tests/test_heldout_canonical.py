"""Canonical frames on held-out real meshes (pybullet_data's assets and Blender's
Suzanne, see ``heldout_meshes.py``), which the rules were not written on.

Each mesh goes through the real loaders as three files: a y-up glTF (GLB: declared up
+y and front +z by the glTF spec; Suzanne's written by Blender's own glTF exporter), its
native-axes OBJ (declares nothing: ``auto``, stability decides) and a z-up OBJ ingested
with ``--source-up z``. Agreement: up within 10° of the hand label (either sign where a
flip is a symmetry), forward within 15° (either sign under a turn about up), symmetry
label equal (geometry only). Figures are printed; the bars below are the measured ones.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from heldout_meshes import HELDOUT, Z_UP_TO_Y_UP, native_mesh, pybullet_data_path, suzanne_files

from pipeline.assets.canonicalize import propose_canonical
from pipeline.assets.ingest import declared_axes
from pipeline.assets.loading import load_model
from pipeline.core.symmetry import parse_symmetry

pytestmark = pytest.mark.skipif(pybullet_data_path() is None, reason="needs pybullet (test extra) for pybullet_data")

#: Measured agreement (14 meshes; see the module docstring). Up: glTF 12/14 and z-up
#: OBJ 12/14 (the sitting teddy leans 33° back and Suzanne rolls over: their declared up
#: is no resting pose, so stability decides and the record says so); native OBJ (auto)
#: 9/14. Forward (where the label has one and up is right): 2/6 declared, 2/5 auto.
BARS = {"gltf": {"up": 12, "forward": 2}, "zobj": {"up": 12, "forward": 2}, "auto": {"up": 9, "forward": 2}}
#: Symmetry labels: 12 of the 12 meshes labelled (two robots are too near-symmetric to judge).
SYMMETRY_BAR = 12
UP_TOL_DEG, FORWARD_TOL_DEG = 10.0, 15.0


def _angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def judge(item, prop, A: np.ndarray) -> dict:
    """Agreement of a proposal on a file whose coordinates are ``A (4, 4)`` of the native ones."""
    sym = parse_symmetry(item.symmetry or "none")
    up_true = A[:3, :3] @ np.asarray(item.up, float)
    flip = sym.name == "sphere" or sym.order_about["x"] >= 2 or sym.order_about["z"] >= 2
    up_err = _angle(prop.up_source, up_true)
    up_ok = sym.name == "sphere" or up_err < UP_TOL_DEG or (flip and 180.0 - up_err < UP_TOL_DEG)
    forward_ok = axis_ok = None
    if item.forward is not None and up_ok:
        f_true = A[:3, :3] @ np.asarray(item.forward, float)
        err = _angle(prop.forward_source, f_true)
        forward_ok = err < FORWARD_TOL_DEG or (sym.order_about["y"] >= 2 and 180.0 - err < FORWARD_TOL_DEG)
        axis_ok = min(err, 180.0 - err) < FORWARD_TOL_DEG
    return {"up": up_ok, "up_err": up_err, "forward": forward_ok, "forward_axis": axis_ok,
            "symmetry": None if item.symmetry is None else prop.symmetry.name == item.symmetry}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """mode → [(item, proposal, judgement, loaded model)] over every held-out mesh."""
    work = tmp_path_factory.mktemp("heldout")
    out = {"gltf": [], "auto": [], "zobj": []}
    for item in HELDOUT:
        native = native_mesh(item, work)
        to_y = Z_UP_TO_Y_UP if item.native_up == "z" else np.eye(4)
        to_z = np.linalg.inv(Z_UP_TO_Y_UP) if item.native_up == "y" else np.eye(4)
        files = {}
        if item.source == "suzanne":
            files["gltf"] = (suzanne_files(work)[1], to_y)  # Blender's own glTF export
        else:
            files["gltf"] = (work / f"{item.name}.glb", to_y)
            trimesh.Trimesh(native.vertices, native.faces, process=False).apply_transform(to_y).export(files["gltf"][0])
        files["auto"] = (work / f"{item.name}_native.obj", np.eye(4))
        files["zobj"] = (work / f"{item.name}_zup.obj", to_z)
        for mode in ("auto", "zobj"):
            trimesh.Trimesh(native.vertices, native.faces, process=False).apply_transform(files[mode][1]).export(files[mode][0])
        for mode, (path, A) in files.items():
            loaded = load_model(path)
            prop = propose_canonical(loaded.mesh, **declared_axes(loaded, "z" if mode == "zobj" else None).as_kwargs())
            out[mode].append((item, prop, judge(item, prop, A), loaded))
    return out


def _figures(rows) -> dict:
    fw = [j["forward"] for _, _, j, _ in rows if j["forward"] is not None]
    axis = [j["forward_axis"] for _, _, j, _ in rows if j["forward_axis"] is not None]
    sy = [j["symmetry"] for _, _, j, _ in rows if j["symmetry"] is not None]
    return {"up": sum(j["up"] for _, _, j, _ in rows), "n": len(rows), "forward": sum(fw), "n_forward": len(fw),
            "forward_axis": sum(axis),
            "symmetry": sum(sy), "n_symmetry": len(sy)}


@pytest.mark.parametrize("mode", ["gltf", "zobj", "auto"])
def test_agreement_on_held_out_meshes(results, mode):
    rows = results[mode]
    f = _figures(rows)
    print(f"\nheld-out {mode}: up {f['up']}/{f['n']}, forward {f['forward']}/{f['n_forward']} "
          f"(axis {f['forward_axis']}/{f['n_forward']}), "
          f"symmetry {f['symmetry']}/{f['n_symmetry']}; wrong up: "
          + ", ".join(f"{it.name} ({j['up_err']:.0f} deg)" for it, _, j, _ in rows if not j["up"]))
    assert f["up"] >= BARS[mode]["up"], [(it.name, round(j["up_err"])) for it, _, j, _ in rows if not j["up"]]
    assert f["forward"] >= BARS[mode]["forward"]
    assert f["symmetry"] >= SYMMETRY_BAR, [(it.name, p.symmetry.name) for it, p, j, _ in rows if j["symmetry"] is False]


@pytest.mark.parametrize("mode", ["gltf", "zobj"])
def test_tall_and_legged_objects_stand_when_the_file_declares_up(results, mode):
    """Mug and domino stand (stability alone lays the domino flat); the table, the race
    car, the A1 quadruped, the Husky and R2-D2 stand on their legs and wheels."""
    for item, prop, j, _ in results[mode]:
        if item.kind in ("tall", "legged"):
            assert j["up"], (item.name, j["up_err"])
            assert prop.scores["up_origin"] == "declared" and prop.scores["up_confidence"] >= 0.75, item.name


def test_declared_up_respected_where_the_model_stands_on_it(results):
    """Wherever the declared up is a resting pose it is the up, exactly (or snapped to the
    resting face within 5°); where it is not, the record says so and its confidence is low."""
    for mode in ("gltf", "zobj"):
        declared = np.array([0.0, 1.0, 0.0]) if mode == "gltf" else np.array([0.0, 0.0, 1.0])
        for item, prop, j, _ in results[mode]:
            sc = prop.scores
            if sc["up_origin"] == "declared":
                assert _angle(prop.up_source, declared) <= 5.0 + 1e-9, (mode, item.name)
                assert "declared by" in sc["up_reason"]
            else:
                assert sc["up_origin"] == "stability" and "would topple" in sc["up_reason"], (mode, item.name)
                assert any("not a resting pose" in w for w in prop.warnings)
                assert sc["up_confidence"] < 0.5, (mode, item.name)
    # the two whose declared up topples are the sitting teddy and Suzanne
    assert sorted(it.name for it, p, _, _ in results["gltf"] if p.scores["up_origin"] != "declared") == ["suzanne", "teddy"]


def test_legs_and_wheels_without_a_declared_up(results):
    """Native OBJs declare nothing: the table and the A1 (more stable upside down) stand on
    their legs through the legs cue; the race car and the Husky by stability. R2-D2 (two
    legs and a caster) lies on its side: measured, not hidden."""
    by_name = {it.name: (p, j) for it, p, j, _ in results["auto"]}
    for name in ("table", "a1"):
        prop, j = by_name[name]
        assert j["up"] and prop.scores["up_method"] == "legs", name
        assert prop.scores["legs"]["n_contacts"] >= 4
    for name in ("racecar", "husky"):
        assert by_name[name][1]["up"], name
    legged = [j["up"] for it, _, j, _ in results["auto"] if it.kind == "legged"]
    print(f"\nlegged/wheeled, native OBJ (auto): up {sum(legged)}/{len(legged)}")
    assert sum(legged) >= 4
    # nothing else is mistaken for legs
    assert [it.name for it, p, _, _ in results["auto"] if p.scores["up_method"] == "legs"] == ["table", "a1"]


def test_forward_sign_guess_and_confidence_are_recorded(results):
    """The sign is a guess unless declared (glTF front) or moot by symmetry, and a guessed
    sign never carries more than half confidence; glTF's front signs the axis when it lies
    along it (the bunny faces +z in its glTF)."""
    for mode, rows in results.items():
        for item, prop, _, _ in rows:
            sc = prop.scores
            assert 0.0 <= sc["up_confidence"] <= 1.0 and 0.0 <= sc["forward_confidence"] <= 1.0
            moot = prop.symmetry.order_about["y"] >= 2
            assert sc["forward_sign_guess"] == (sc["sign_method"] != "declared" and not moot), (mode, item.name)
            if mode != "gltf":
                assert sc["sign_method"] != "declared"
            if sc["forward_sign_guess"]:
                assert sc["forward_confidence"] <= 0.5, (mode, item.name)
    gltf = {it.name: p for it, p, _, _ in results["gltf"]}
    assert gltf["bunny"].scores["sign_method"] == "declared"
    assert gltf["bunny"].forward_source @ np.array([0.0, 0.0, 1.0]) > 0.9


def test_loaders_declare_gltf_y_up_and_nothing_for_obj(results):
    for item, _, _, loaded in results["gltf"]:
        assert loaded.declared_up == "y" and "glTF" in loaded.declared_by, item.name
    for item, _, _, loaded in results["auto"]:
        assert loaded.declared_up is None, item.name


def test_ingest_records_orientation(tmp_path, results):
    """Through ``poseforge ingest``: the glTF table's record says declared, the native
    OBJ table's says stability (legs), each with a confidence and a reason."""
    import argparse

    from pipeline.assets.catalog import Catalog
    from pipeline.commands import ingest as ingest_cmd

    work = Path(results["gltf"][0][3].path).parent
    src = tmp_path / "src"
    src.mkdir()
    for name in ("table.glb", "table_native.obj"):
        (src / name).write_bytes((work / name).read_bytes())
    parser = argparse.ArgumentParser()
    ingest_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(["ingest", str(src), "--catalog", str(tmp_path / "cat"), "--workers", "1", "-q"])
    assert args.func(args) == 0
    recs = {Path(r.source_path).name: r for r in Catalog.load(tmp_path / "cat")}
    glb, obj = recs["table.glb"].orientation, recs["table_native.obj"].orientation
    assert glb["up_source"] == "declared" and glb["declared_up"] == [0.0, 1.0, 0.0] and "glTF" in glb["declared_by"]
    assert obj["up_source"] == "stability" and "feet/wheels" in obj["up_reason"] and obj["declared_up"] is None
    for o in (glb, obj):
        assert 0.0 < o["up_confidence"] <= 1.0 and isinstance(o["forward_sign_guess"], bool) and o["up_reason"]
    # both stand the table on its legs: canonical +y is up in the written model
    for rec in recs.values():
        model = trimesh.load(str(tmp_path / "cat" / rec.files["glb"]), force="mesh", process=False)
        top = model.vertices[:, 1] > model.bounds[1, 1] - 0.1 * rec.size[1]
        assert top.sum() > 0 and model.area_faces[np.all(top[model.faces], axis=1)].sum() > 0.3 * model.area / 2


def test_legs_cue_fires_on_no_random_object():
    """False positives of the legs cue: 30 of pybullet_data's random objects (rocks and
    blobs, no legs); none is stood on "legs" (measured 0 of 60)."""
    paths = sorted(p for p in (pybullet_data_path() / "random_urdfs").glob("*/*.obj")
                   if "vhacd" not in p.name and "col" not in p.name)[:30]
    assert len(paths) == 30
    fired = []
    for path in paths:
        m = trimesh.load(str(path), force="mesh", process=False)
        prop = propose_canonical(trimesh.Trimesh(m.vertices, m.faces, process=False))
        if prop.scores["up_method"] == "legs":
            fired.append(path.parent.name)
    assert fired == []
