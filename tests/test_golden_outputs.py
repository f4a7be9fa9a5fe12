"""Golden outputs: a tiny benchmark and a tiny DR set of two built-in samples, planned,
rendered and written through the ``render`` CLI, their ground truth compared by sha256
with the digests committed in ``tests/golden/render_digests.json``.

This is the safety net of refactors that must not change behaviour (issue 13): the
catalog's ``models_info.json``, the plans (camera plans and scene specs), every
scene's ``scene_gt``/``scene_camera``/``scene_gt_info``/sidecar JSON, ``depth_gt``,
``mask`` and ``mask_visib`` PNGs, the models (``models_info.json``, PLYs, shape points,
DR texture variants), ``dataset.json`` (its data: the environment record, library versions
and platform, is left out), ``camera.json`` and the BOP19 target lists must stay
byte-identical. RGB (1 spp, no denoiser) and the ideal depth are compared too: they
are bit-stable run to run on the development machine; on another CPU Cycles may differ
in RGB alone, which the failure message makes plain (only ``rgb/`` files listed). The
scenes' resume markers (``.poseforge_scene.json``: timings) and the run summaries are not
compared. JSON is compared as data: the run's temporary folder written ``<ROOT>``, numbers
to 10 significant digits (the last bits are the CPU's, see ``golden_digests``).

Regenerate the digests only for an intended behaviour change, and say why in the commit::

    POSEFORGE_UPDATE_GOLDEN=1 .venv/bin/python -m pytest -q tests/test_golden_outputs.py
"""
from __future__ import annotations

from pathlib import Path

import pytest
from benchmark_fixtures import run_render_cli as run_cli
from golden_digests import assert_matches_golden, file_digest

from pipeline.commands import render

GOLDEN = Path(__file__).resolve().parent / "golden" / "render_digests.json"
SAMPLES = ("plain_box", "mug")
COMMON = ["--resolution", "64x48", "--samples", "1", "--denoiser", "none", "--depth", "ideal", "--quiet"]
BENCHMARK_ARGS = ["--views", "1", "--candidates", "40", "--visibility", "1,0.5", *COMMON]
DR_ARGS = ["--objects", "plain_box", "--scenes", "1", "--views", "2", "--variants", "1", "--pool", "2",
           "--distractors", "1", "--placement", "separated", *COMMON]
#: Image folders of a BOP scene whose PNGs are compared (RGB included: bit-stable run to
#: run at 1 spp without a denoiser on this machine, checked twice; depth/ is the ideal model).
GT_IMAGE_DIRS = ("depth_gt", "mask", "mask_visib", "rgb", "depth")
#: Run-specific files: wall times, worker RSS (not ground truth).
RUN_SPECIFIC = ("render_summary.json", "report.json")


def _ground_truth_files(out: Path, split: str) -> list:
    """The ground-truth files of a written BOP dataset folder (sorted paths)."""
    files = sorted(p for p in out.glob("*.json") if p.name not in RUN_SPECIFIC)
    for d in ("models", "models_textured", "camera_plans"):  # models_textured: DR only; camera_plans: benchmark
        files += sorted(p for p in (out / d).rglob("*") if p.is_file())
    for scene in sorted((out / split).iterdir()):
        files += sorted(p for p in scene.glob("*.json") if not p.name.startswith("."))  # not the resume marker
        for d in GT_IMAGE_DIRS:
            files += sorted((scene / d).glob("*.png"))
    return files


def _spec_files(out: Path) -> list:
    """The saved plan and the scene spec of every raw frame."""
    state = out / render.STATE_DIR
    return sorted(state.glob("*.json")) + sorted(state.glob("raw/*/*/*/spec.json"))


def _render_golden_set(root: Path) -> dict:
    """Samples → catalog → benchmark + DR set under ``root``; ``{relative path: sha256}``."""
    from pipeline.assets.ingest import SourceItem, ingest
    from pipeline.assets.samples import write_samples

    write_samples(root / "samples")
    catalog = root / "catalog"
    ingest([SourceItem(str(root / "samples" / f"{name}.glb"), record_id=name) for name in SAMPLES], catalog, workers=1)
    bench, dr = root / "bench", root / "dr"
    assert run_cli(["render", "benchmark", "--catalog", str(catalog), "--out", str(bench), "--split", "all",
                    *BENCHMARK_ARGS]) == 0
    assert run_cli(["render", "dr", "--catalog", str(catalog), "--out", str(dr), *DR_ARGS]) == 0
    files = [catalog / "models_info.json", *_ground_truth_files(bench, "test"), *_spec_files(bench),
             *_ground_truth_files(dr, "train_pbr"), *_spec_files(dr)]
    return {str(p.relative_to(root)): file_digest(p, root) for p in files}


@pytest.mark.blender
def test_ground_truth_matches_golden_digests(tmp_path):
    digests = _render_golden_set(tmp_path)
    # The set must exercise both recipes: specs, every GT folder of both kinds of dataset.
    assert any(k.startswith("bench/test/") and "/mask_visib/" in k for k in digests)
    assert any(k.startswith("dr/train_pbr/") and "/depth_gt/" in k for k in digests)
    assert "bench/.poseforge/plan.json" in digests and "dr/.poseforge/plan_dr.json" in digests
    assert_matches_golden(digests, GOLDEN, "ground truth files")
