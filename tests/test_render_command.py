"""`poseforge render benchmark` end to end on a tiny catalog: the BOP dataset's masks
and depth checked against ray casts of the models at the written GT poses, resume after
a kill equals an uninterrupted run, 1 and 2 workers give the same ground truth."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from benchmark_fixtures import make_catalog
from benchmark_fixtures import run_render_cli as run_cli
from kill_helpers import run_and_kill
from PIL import Image

from pipeline.commands import render
from pipeline.core.errors import InputError
from pipeline.core.frames import pose_from_bop
from pipeline.geometry.raycast import RaycastScene

REPO = Path(__file__).resolve().parents[1]
ARGS = ["--views", "2", "--candidates", "40", "--visibility", "1,0.5", "--resolution", "96x72", "--samples", "1",
        "--denoiser", "none", "--quiet"]
N_IMAGES = 2 * 2 * 2  # objects × views × levels


def _gt_bytes(out: Path) -> dict:
    files = {}
    for p in sorted(out.glob("test/*/*")):
        if p.is_file() and p.suffix == ".json":
            files[str(p.relative_to(out))] = p.read_bytes()
        elif p.is_dir() and p.name in ("mask", "mask_visib", "depth_gt", "depth"):
            for f in sorted(p.iterdir()):
                files[str(f.relative_to(out))] = f.read_bytes()
    return files


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    return make_catalog(tmp_path_factory.mktemp("catalog"), names=("lpart", "crate")).root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, catalog):
    out = tmp_path_factory.mktemp("ds")
    assert run_cli(["render", "benchmark", "--catalog", str(catalog), "--out", str(out), *ARGS]) == 0
    return out


def _png(p):
    return np.asarray(Image.open(p))


@pytest.mark.blender
def test_dataset_matches_geometry(dataset, catalog):
    summary = json.loads((dataset / render.SUMMARY_FILE).read_text())
    assert summary["images_rendered"] == N_IMAGES and summary["images_written"] == N_IMAGES
    assert set(summary["seconds_per_image"]) >= {"planning", "rendering", "annotating", "writing"}
    models = {1: "lpart", 2: "crate"}
    checked = 0
    for scene in sorted((dataset / "test").iterdir()):
        gt = json.loads((scene / "scene_gt.json").read_text())
        cams = json.loads((scene / "scene_camera.json").read_text())
        info = json.loads((scene / "scene_gt_info.json").read_text())
        side = json.loads((scene / "scene_objaversepose.json").read_text())
        for im, entries in gt.items():
            K = np.asarray(cams[im]["cam_K"]).reshape(3, 3)
            depth_gt = _png(scene / "depth_gt" / f"{int(im):06d}.png").astype(float) * cams[im]["depth_scale"]
            for k, e in enumerate(entries):
                mesh = trimesh.load(Path(catalog) / "models" / models[e["obj_id"]] / "model.ply", process=False)
                R, t = pose_from_bop(e["cam_R_m2c"], e["cam_t_m2c"])
                T_cam_m = np.eye(4)
                T_cam_m[:3, :3], T_cam_m[:3, 3] = R, t * 1000.0
                # The model in mm posed in the camera frame; the camera at the origin.
                ref = RaycastScene([mesh], [T_cam_m]).render(K, np.eye(4), 96, 72).depth
                amodal = _png(scene / "mask" / f"{int(im):06d}_{k:06d}.png") > 0
                visib = _png(scene / "mask_visib" / f"{int(im):06d}_{k:06d}.png") > 0
                iou = (amodal & (ref > 0)).sum() / max(1, (amodal | (ref > 0)).sum())
                assert iou >= 0.98, (scene.name, im, iou)
                assert np.median(np.abs(depth_gt[visib] - ref[visib])) < 1.0  # mm
                vf = info[im][k]["visib_fract"]
                assert abs(vf - visib.sum() / amodal.sum()) < 0.01
                target = 1.0 - side[im][k]["occlusion_level"]
                assert abs(vf - target) <= 0.05 + 1e-9 or any(
                    m["key"].endswith(f"{int(im):06d}") for m in json.loads((dataset / "report.json").read_text())["missed_visibility"])
                checked += 1
    assert checked == N_IMAGES
    # ... and the independent validator agrees.
    from pipeline.bop.validate import validate_dataset

    report = validate_dataset(dataset)
    assert report.ok, report.summary()


_KILL_SCRIPT = """
from test_render_command import run_cli
sys.exit(run_cli({argv!r}))
"""


@pytest.mark.blender
def test_resume_after_kill_and_worker_count_give_the_same_dataset(dataset, catalog, tmp_path):
    out = tmp_path / "ds"
    argv = ["render", "benchmark", "--catalog", str(catalog), "--out", str(out), *ARGS]
    n_done = run_and_kill(_KILL_SCRIPT.format(argv=argv), out, ".poseforge/raw/test/*/*/meta.json", 3)
    assert 3 <= n_done < N_IMAGES
    assert run_cli(argv + ["--workers", "2"]) == 0
    summary = json.loads((out / render.SUMMARY_FILE).read_text())
    assert summary["images_skipped"] == n_done and summary["images_rendered"] == N_IMAGES - n_done
    reference = _gt_bytes(dataset)
    assert len(reference) > 3 * N_IMAGES and _gt_bytes(out) == reference
    # A re-run renders and writes nothing new and changes nothing.
    assert run_cli(argv) == 0
    summary = json.loads((out / render.SUMMARY_FILE).read_text())
    assert summary["images_rendered"] == 0 and summary["images_skipped"] == N_IMAGES
    assert _gt_bytes(out) == reference


def test_cli_errors(catalog, tmp_path, monkeypatch, capsys):
    with pytest.raises(SystemExit) as e:
        run_cli(["render", "benchmark", "--catalog", str(catalog), "--out", str(tmp_path), "--resolution", "640"])
    assert e.value.code == 2 and "640x480" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run_cli(["render", "benchmark", "--catalog", str(catalog), "--out", str(tmp_path), "--visibility", "1,1.5"])
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(InputError, match="needs the 'ray' package"):
        run_cli(["render", "benchmark", "--catalog", str(catalog), "--out", str(tmp_path / "r"), *ARGS,
                 "--backend", "ray"])
    with pytest.raises(InputError, match="catalog.json"):
        run_cli(["render", "benchmark", "--catalog", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x"), *ARGS])


def test_overrides_map_flags_to_template_keys():
    parser = argparse.ArgumentParser()
    render.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["render", "benchmark", "--catalog", "c", "--out", "o", "--views", "3",
                              "--visibility", "1,0.6", "--resolution", "320x240", "--seed", "5", "--depth", "parametric"])
    o = render.template_overrides(args)
    assert o["views.n_views"] == 3 and o["visibility.levels"] == [1.0, 0.6] and o["camera.resolution"] == [320, 240]
    assert o["seed"] == 5 and o["output.depth_model"] == "parametric" and o["render.samples"] is None


@pytest.mark.blender
def test_benchmark_ships_the_canonical_pair_list(dataset):
    """``relative_rotation_pairs.json`` beside the GT is the list ``eval`` scores on,
    re-derived here from the files (every anchor/query is a real image of its object)."""
    from pipeline.bop.reader import BopDataset
    from pipeline.evaluation.references import PAIRS_FILE, canonical_pairs

    shipped = json.loads((dataset / PAIRS_FILE).read_text())
    pairs = [(p["scene_id"], p["obj_id"], p["ref_im_id"], p["query_im_id"]) for p in shipped["pairs"]]
    ds = BopDataset(dataset)
    assert pairs and pairs == canonical_pairs(ds)
    for scene_id, obj_id, ref, query in pairs:
        assert ref != query
        for im in (ref, query):
            assert obj_id in [g.obj_id for g in ds.gt(scene_id, im)]
