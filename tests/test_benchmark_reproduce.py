"""The benchmark protocol's defaults (held-out split, D415 depth, unreviewed models
counted and refusable) and a benchmark two labs can both render: the objects file,
the reproduction record in dataset.json, ``--from-dataset`` re-rendering the same
ground truth from another catalog, refusal when a model differs, and ``validate``
confirming the recorded models."""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pytest
from benchmark_fixtures import make_catalog, raycast_raw_frame, small_overrides
from benchmark_fixtures import run_render_cli as run_cli

from pipeline.assets.catalog import Catalog
from pipeline.bop.validate import validate_dataset
from pipeline.bop.writer import write_benchmark_dataset
from pipeline.commands import render
from pipeline.core.errors import InputError
from pipeline.core.io_utils import dumps_json, sha256_file
from pipeline.core.resources import data_file
from pipeline.planning.benchmark import (
    load_template,
    plan_benchmark,
    plan_from_dataset,
    read_objects_file,
    reproduction_record,
    template_sha256,
    with_reproduction,
)
from pipeline.scene.frame_key import raw_frame_dir

TINY = small_overrides(n_views=1, resolution=(96, 72), **{"views.n_candidates": 40, "visibility.levels": [1.0, 0.5]})


def _catalog(root: Path, train=(), reviewed=()) -> Catalog:
    cat = make_catalog(root)
    for rid in train:
        cat.records[rid].split = "train"
    for rid, fields in dict(reviewed).items():
        cat.records[rid].provenance.update({f: "manual" for f in fields})
    cat.save()
    return Catalog.load(root)


def _write(plan, root: Path) -> Path:
    """Ray-cast raw frames of ``plan`` and write its BOP dataset under ``root``."""
    raw = root / "raw"
    for spec in plan.specs:
        raycast_raw_frame(spec, raw_frame_dir(raw, spec))
    write_benchmark_dataset(plan, raw, root / "ds")
    return root / "ds"


def _gt_files(ds: Path) -> dict:
    """Every ground-truth file of a dataset (JSON, masks, depth; RGB too), by relative path."""
    out = {}
    for p in sorted(ds.rglob("*")):
        rel = p.relative_to(ds)
        if p.is_file() and rel.parts[0] == "test" and not p.name.startswith("."):
            out[str(rel)] = p.read_bytes()
    for name in ("camera.json", "test_targets_bop19.json", "models/models_info.json"):
        out[name] = (ds / name).read_bytes()
    for p in sorted((ds / "models").glob("obj_*.ply")):
        out[str(p.relative_to(ds))] = p.read_bytes()
    return out


def _relabelled_copy(src: Path, dst: Path, obj_ids: dict) -> Catalog:
    """Another lab's catalog: the same model files at another path, numbered differently."""
    shutil.copytree(src, dst)
    cat = Catalog.load(dst)
    for rid, obj_id in obj_ids.items():
        cat.records[rid].obj_id = obj_id
    cat.save()
    return Catalog.load(dst)


# --- defaults ------------------------------------------------------------------------
def test_renders_the_held_out_split_by_default(tmp_path):
    cat = _catalog(tmp_path / "cat", train=("mug",))
    assert load_template()["records"] == {"split": "test", "require_reviewed": False}
    default = plan_benchmark(cat, overrides=TINY)
    assert [o["catalog_id"] for o in default.objects] == ["lpart", "crate"]
    assert {s.frame["split"] for s in default.specs} == {"test"}  # the BOP folder stays test/
    train = plan_benchmark(cat, overrides={**TINY, "records.split": "train"})
    assert [o["catalog_id"] for o in train.objects] == ["mug"]
    every = plan_benchmark(cat, overrides={**TINY, "records.split": "all"})
    assert [o["catalog_id"] for o in every.objects] == ["lpart", "mug", "crate"]
    # Asked for by id but outside the split: said, not silently dropped.
    picked = plan_benchmark(cat, overrides=TINY, record_ids=["mug", "lpart"])
    assert [o["catalog_id"] for o in picked.objects] == ["lpart"]
    assert picked.metadata.selection.excluded_by_split == ["mug"]
    with pytest.raises(InputError, match="no record 'nope'"):
        plan_benchmark(cat, overrides=TINY, record_ids=["nope"])
    with pytest.raises(InputError, match=r"records\.split \(override\): expected one of test, train, all, got 'val'"):
        plan_benchmark(cat, overrides={**TINY, "records.split": "val"})


def test_depth_defaults_to_the_parametric_d415(tmp_path):
    tpl = load_template()
    assert tpl["output"]["depth_model"] == "parametric" and tpl["output"]["depth_profile"] is None
    cat = _catalog(tmp_path / "cat")
    plan = plan_benchmark(cat, overrides=TINY, record_ids=["crate"])
    ds = _write(plan, tmp_path)
    data = json.loads((ds / "dataset.json").read_text())
    assert data["depth"]["model"] == "parametric"
    # ... and the CLI leaves the template's choice alone unless --depth is given.
    parser = argparse.ArgumentParser()
    render.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["render", "benchmark", "--catalog", "c", "--out", "o"])
    assert render.template_overrides(args)["output.depth_model"] is None
    args = parser.parse_args(["render", "benchmark", "--catalog", "c", "--out", "o", "--depth", "ideal",
                              "--split", "all", "--require-reviewed"])
    o = render.template_overrides(args)
    assert o["output.depth_model"] == "ideal" and o["records.split"] == "all" and o["records.require_reviewed"] is True


def test_unreviewed_models_are_counted_warned_and_refused_on_request(tmp_path):
    cat = _catalog(tmp_path / "cat", reviewed={"lpart": ("pose", "symmetry"), "mug": ("pose",)})
    plan = plan_benchmark(cat, overrides=TINY)
    assert plan.metadata.unreviewed == [
        {"catalog_id": "mug", "obj_id": 2, "fields": ["symmetry"]},
        {"catalog_id": "crate", "obj_id": 3, "fields": ["pose", "symmetry"]}]
    ds = _write(plan, tmp_path)
    data = json.loads((ds / "dataset.json").read_text())
    assert data["unreviewed_models"]["count"] == 2
    assert [m["catalog_id"] for m in data["unreviewed_models"]["models"]] == ["mug", "crate"]
    md = (ds / "report.md").read_text()
    assert "Warning: 2 of the rendered models are not reviewed" in md
    assert "- crate (obj 3): pose, symmetry auto" in md and "- mug (obj 2): symmetry auto" in md
    with pytest.raises(InputError) as e:
        plan_benchmark(cat, overrides={**TINY, "records.require_reviewed": True})
    msg = str(e.value)
    assert "2 of 3 models are not reviewed" in msg and "mug (symmetry auto)" in msg
    assert "crate (pose, symmetry auto)" in msg and "lpart" not in msg and "catalog.json" in msg
    # Reviewed models alone render under --require-reviewed.
    ok = plan_benchmark(cat, overrides={**TINY, "records.require_reviewed": True}, record_ids=["lpart"])
    assert [o["catalog_id"] for o in ok.objects] == ["lpart"] and ok.metadata.unreviewed == []


def test_objects_file_takes_ids_sha256s_and_objaverse_uids(tmp_path):
    cat = make_catalog(tmp_path / "cat")
    uid = "0123456789abcdef0123456789abcdef"
    cat.records["crate"].source_path = f"/objaverse/glbs/000-001/{uid}.glb"
    cat.save()
    cat = Catalog.load(cat.root)
    lst = tmp_path / "objects.txt"
    lst.write_text(f"# benchmark objects\nmug   # by catalog id\n{cat.records['lpart'].source_sha256.upper()}\n\n"
                   f"{uid}\nmug\n")
    assert read_objects_file(lst, cat) == ["mug", "lpart", "crate"]
    lst.write_text("mug\nnot-a-model\n# fine\n" + "f" * 64 + "\n")
    with pytest.raises(InputError) as e:
        read_objects_file(lst, cat)
    assert "line 2: 'not-a-model'" in str(e.value) and "line 4" in str(e.value) and str(lst) in str(e.value)
    with pytest.raises(InputError, match="objects file not found"):
        read_objects_file(tmp_path / "missing.txt", cat)


# --- reproducibility -------------------------------------------------------------------
@pytest.fixture(scope="module")
def old(tmp_path_factory):
    """A recorded benchmark of two targets (the third model is only an occluder)."""
    root = tmp_path_factory.mktemp("old")
    cat = make_catalog(root / "cat")
    plan = plan_benchmark(cat, overrides=TINY, record_ids=["lpart", "mug"])
    with_reproduction(plan, reproduction_record(plan, {"name": "benchmark.yaml", "sha256": template_sha256()}, TINY))
    return cat, plan, _write(plan, root)


def test_dataset_json_pins_assets_template_overrides_and_seed(old):
    cat, plan, ds = old
    rep = json.loads((ds / "dataset.json").read_text())["reproduce"]
    assert rep["template"]["sha256"] == sha256_file(data_file("scene_templates/benchmark.yaml"))
    assert rep["cli_overrides"]["views.n_views"] == 1 and rep["seed"] == 0
    by_id = {a["catalog_id"]: a for a in rep["assets"]}
    pools = {i for pool in rep["occluder_pools"].values() for i in pool}
    assert {a["catalog_id"] for a in rep["assets"] if a["role"] == "target"} == {"lpart", "mug"}
    assert {a["catalog_id"] for a in rep["assets"] if a["role"] == "occluder"} == pools - {"lpart", "mug"}
    for rid, a in by_id.items():
        assert a["source_sha256"] == cat.records[rid].source_sha256 and a["obj_id"] == cat.records[rid].obj_id
        assert a["files_sha256"] == {"model.glb": sha256_file(cat.glb_path(rid)), "model.ply": sha256_file(cat.ply_path(rid))}


def test_from_dataset_re_renders_the_same_benchmark_from_another_catalog(old, tmp_path):
    cat, plan, ds = old
    # Another lab: the same files elsewhere, numbered differently, plus a model of its own.
    other = _relabelled_copy(cat.root, tmp_path / "other_cat", {"crate": 1, "lpart": 7, "mug": 4})
    extra = make_catalog(tmp_path / "extra", ("crate",))
    shutil.copytree(extra.model_dir("crate"), other.model_dir("box2"))
    other.records["box2"] = extra.records["crate"]
    other.records["box2"].id, other.records["box2"].obj_id, other.records["box2"].source_sha256 = "box2", 2, "e" * 64
    other.save()
    new_plan, record = plan_from_dataset(ds / "dataset.json", other.root)
    strip = lambda p: [dumps_json({**s.to_dict(), "objects": [{**o, "mesh_path": None} for o in s.to_dict()["objects"]]})
                       for s in p.specs]
    assert strip(new_plan) == strip(plan)  # the same scenes, only the model paths differ
    assert all(str(other.root) in o.mesh_path for s in new_plan.specs for o in s.objects if o.mesh_path)
    with_reproduction(new_plan, reproduction_record(new_plan, record["template"], record["cli_overrides"]))
    new_ds = _write(new_plan, tmp_path / "new")
    assert _gt_files(new_ds) == _gt_files(ds)
    report = validate_dataset(new_ds)
    assert report.ok, report.summary()


def test_from_dataset_refuses_a_model_that_differs(old, tmp_path):
    cat, plan, ds = old
    other = _relabelled_copy(cat.root, tmp_path / "other_cat", {})
    with open(other.ply_path("mug"), "ab") as f:
        f.write(b"\n")  # one byte more: another model
    with pytest.raises(InputError) as e:
        plan_from_dataset(ds / "dataset.json", other.root)
    msg = str(e.value)
    assert "mug: model.ply sha256" in msg and "differs" in msg and str(ds / "dataset.json") in msg
    shutil.rmtree(other.model_dir("mug"))
    del other.records["mug"]
    other.save()
    with pytest.raises(InputError, match="mug: no record with source sha256"):
        plan_from_dataset(ds, other.root)


def test_validate_confirms_the_recorded_models(old, tmp_path):
    cat, plan, ds = old
    assert validate_dataset(ds).ok
    copy = tmp_path / "ds"
    shutil.copytree(ds, copy)
    ply = copy / "models" / "obj_000002.ply"
    ply.write_bytes(ply.read_bytes() + b"\n")
    rep = validate_dataset(copy)
    assert not rep.ok and any("obj_000002.ply" in e and "sha256 differs" in e and "'mug'" in e for e in rep.errors)


# --- the CLI, rendered by Blender ------------------------------------------------------
ARGS = ["--views", "1", "--candidates", "20", "--visibility", "1,0.5", "--resolution", "96x72", "--samples", "1",
        "--denoiser", "none", "--quiet"]


@pytest.mark.blender
def test_cli_round_trip_renders_identical_ground_truth_and_rgb(tmp_path):
    cat = make_catalog(tmp_path / "cat")
    lst = tmp_path / "objects.txt"
    lst.write_text(f"crate\n{cat.records['lpart'].source_sha256}  # the bracket\n")
    old_ds = tmp_path / "old"
    assert run_cli(["render", "benchmark", "--catalog", str(cat.root), "--out", str(old_ds),
                    "--objects-file", str(lst), *ARGS]) == 0
    old_json = json.loads((old_ds / "dataset.json").read_text())
    assert old_json["depth"]["model"] == "parametric"  # the protocol's default sensor
    assert [o["catalog_id"] for o in old_json["objects"]] == ["lpart", "crate"]
    assert old_json["reproduce"]["template"]["name"] == "benchmark.yaml"
    assert old_json["versions"]["blender"] and old_json["versions"]["cycles"] == old_json["versions"]["blender"]
    assert "render_device" in old_json

    other = _relabelled_copy(cat.root, tmp_path / "lab_b" / "cat", {"crate": 5, "lpart": 9, "mug": 1})
    new_ds = tmp_path / "lab_b" / "ds"
    with pytest.raises(InputError, match="drop --views"):
        run_cli(["render", "benchmark", "--catalog", str(other.root), "--out", str(new_ds),
                 "--from-dataset", str(old_ds / "dataset.json"), "--views", "2", "--quiet"])
    assert run_cli(["render", "benchmark", "--catalog", str(other.root), "--out", str(new_ds),
                    "--from-dataset", str(old_ds / "dataset.json"), "--quiet"]) == 0
    old_files, new_files = _gt_files(old_ds), _gt_files(new_ds)
    assert any("/rgb/" in k for k in old_files) and any("/mask_visib/" in k for k in old_files)
    assert new_files.keys() == old_files.keys()
    assert [k for k in old_files if old_files[k] != new_files[k]] == []  # GT and RGB byte-identical
    new_json = json.loads((new_ds / "dataset.json").read_text())
    assert new_json["parameters"] == old_json["parameters"]
    assert new_json["reproduce"]["from_dataset"] == str((old_ds / "dataset.json").resolve())
    keep = lambda a: {k: v for k, v in a.items() if k != "source_path"}
    assert [keep(a) for a in new_json["reproduce"]["assets"]] == [keep(a) for a in old_json["reproduce"]["assets"]]
    report = validate_dataset(new_ds)
    assert report.ok, report.summary()
