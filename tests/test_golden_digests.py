"""The golden-digest mechanism pins data, not the machine: a ``dataset.json`` whose
environment record (library versions, platform string, render devices) changed still
matches, and so does a float that differs in its last bit (another CPU's rounding), while a
changed pose (by a nanometre), seed or parameter does not."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from golden_digests import assert_matches_golden, file_digest

from pipeline.bop import schema


def _write_set(root: Path, *, trimesh: str = "4.4.0", platform: str = "Linux-6.1.0-x86_64",
               device: str = "CPU fake", t_mm: float = 412.5, seed: int = 7) -> dict:
    """A two-file dataset under ``root``; ``{relative path: digest}`` as the golden tests take it."""
    (root / "test" / "000001").mkdir(parents=True, exist_ok=True)
    dataset = {"protocol": "objaversepose", "seed": seed, "parameters": {"views": 20},
               "versions": {"poseforge": "0.1.0", "blender": ["5.0.1"]},
               "software": {"python": "3.11.7", "trimesh": trimesh, "platform": platform, "renderers": ["Blender 5.0.1"]},
               "render_device": [device], "split": "test", "path": str(root / "test")}
    scene_gt = {"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, t_mm], "obj_id": 1}]}
    (root / schema.DATASET_FILE).write_text(json.dumps(dataset, indent=2))
    (root / "test" / "000001" / schema.SCENE_GT_FILE).write_text(json.dumps(scene_gt))
    files = [root / schema.DATASET_FILE, root / "test" / "000001" / schema.SCENE_GT_FILE]
    return {str(p.relative_to(root)): file_digest(p, root) for p in files}


@pytest.fixture
def golden(tmp_path, monkeypatch) -> Path:
    monkeypatch.delenv("POSEFORGE_UPDATE_GOLDEN", raising=False)
    path = tmp_path / "golden.json"
    path.write_text(json.dumps(_write_set(tmp_path / "recorded")))
    return path


def test_changed_environment_matches(tmp_path, golden):
    # another machine: newer trimesh, another kernel, a GPU, a CPU whose float kernels round
    # the last bit otherwise; the run's folder differs too
    digests = _write_set(tmp_path / "elsewhere", trimesh="5.2.5", platform="Linux-6.12.9-aarch64",
                         device="OPTIX NVIDIA H100", t_mm=float(np.nextafter(412.5, 413.0)))
    assert_matches_golden(digests, golden, "ground truth")


@pytest.mark.parametrize("change", [{"t_mm": 412.6}, {"t_mm": 412.5 + 1e-6}, {"seed": 8}])
def test_changed_data_fails(tmp_path, golden, change):
    digests = _write_set(tmp_path / "changed", **change)
    with pytest.raises(AssertionError, match="differ from golden.json: changed"):
        assert_matches_golden(digests, golden, "ground truth")

