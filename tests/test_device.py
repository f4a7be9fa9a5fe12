"""Render devices: the choice (auto → best GPU backend, else the CPU with a warning),
the Cycles probe, and ground truth that does not depend on the device."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from spec_fixtures import make_glb, make_spec

from pipeline.core.errors import InputError
from pipeline.jobs import render_frames
from pipeline.jobs.devices import (
    DeviceChoice,
    choose_device,
    gpu_indices,
    normalize_device,
    probe_devices,
)
from pipeline.jobs.worker_process import worker_command, worker_env

FRAME_FILES = ("gt.exr", "amodal/1.exr", "amodal/2.exr", "amodal/3.exr", "rgb.png")


def test_auto_prefers_optix_then_cuda_hip_oneapi_metal():
    both = {"CUDA": ["RTX A"], "OPTIX": ["RTX A"], "HIP": ["W7900"]}
    assert choose_device("auto", both) == DeviceChoice("auto", "OPTIX", ["RTX A"])
    assert choose_device("auto", {"HIP": ["W7900"], "METAL": ["M2"], "ONEAPI": ["Arc"]}).backend == "HIP"
    assert choose_device("auto", {"METAL": ["M2"], "ONEAPI": ["Arc"]}).backend == "ONEAPI"
    assert choose_device("AUTO", {"METAL": ["M2 Max"]}).gpus == ["M2 Max"]
    assert choose_device("cuda", both) == DeviceChoice("cuda", "CUDA", ["RTX A"])


def test_auto_without_a_gpu_falls_back_to_the_cpu_and_says_so():
    choice = choose_device("auto", {"CUDA": []})
    assert choice.backend == "CPU" and not choice.is_gpu and "rendering on the CPU" in choice.warning
    assert choose_device("cpu", {"OPTIX": ["RTX A"]}) == DeviceChoice("cpu", "CPU")  # cpu means cpu
    assert choose_device(None, {}).backend == "CPU"


def test_an_explicit_backend_that_is_missing_is_an_error():
    with pytest.raises(InputError, match=r"render device optix: Cycles reports no OPTIX device \(it reports CUDA \(2\)\)"):
        choose_device("optix", {"CUDA": ["a", "b"]})
    with pytest.raises(InputError, match="no GPU at all"):
        choose_device("hip", {})
    with pytest.raises(InputError, match="unknown render device 'vulkan'"):
        normalize_device("vulkan")


def test_one_worker_per_gpu_round_robin():
    two = DeviceChoice("cuda", "CUDA", ["g0", "g1"])
    assert gpu_indices(two, 2) == [0, 1] and gpu_indices(two, 3) == [0, 1, 0]
    assert gpu_indices(DeviceChoice("cpu", "CPU"), 2) == [None, None]


def test_local_gpu_workers_get_their_own_gpu_index(tmp_path):
    from pipeline.jobs.backends import new_worker as _make_worker

    w = _make_worker(1, ["python", "batch.py", "worker", "--device", "cuda"], {}, str(tmp_path), 10.0, gpus=[0, 1])
    assert w.command[-2:] == ["--gpu-index", "1"]
    assert _make_worker(0, ["python", "batch.py", "worker"], {}, str(tmp_path), 10.0).command[-1] == "worker"


@pytest.mark.blender
def test_probe_reports_what_cycles_sees():
    gpus = probe_devices(worker_command(), worker_env())
    assert isinstance(gpus, dict) and all(isinstance(v, list) and v for v in gpus.values())
    choice = choose_device("auto", gpus)
    assert choice.is_gpu == bool(gpus)


@pytest.fixture(scope="module")
def glb(tmp_path_factory):
    return make_glb(tmp_path_factory.mktemp("catalog") / "models" / "lpart" / "model.glb")


def _specs(glb):
    return [make_spec(im_id=i, glb=glb, samples=2, width=96, height=72, fx=115, fy=105, cx=50.2, cy=33.1)
            for i in range(2)]


def _files(root: Path) -> dict:
    return {f"{frame.relative_to(root)}/{name}": (frame / name).read_bytes()
            for frame in sorted(root.glob("test/*/*")) for name in FRAME_FILES}


@pytest.mark.blender
def test_auto_without_gpu_renders_what_cpu_renders(glb, tmp_path):
    if probe_devices(worker_command(), worker_env()):
        pytest.skip("this machine has a GPU: auto renders on it (bench/gpu_check.sh compares)")
    cpu = render_frames(_specs(glb), tmp_path / "cpu", device="cpu", progress=False)
    auto = render_frames(_specs(glb), tmp_path / "auto", device="auto", progress=False)
    assert cpu.ok and auto.ok and cpu.warnings == [] and len(auto.warnings) == 1
    assert auto.device["backend"] == "CPU" and "no GPU" in auto.warnings[0]
    assert "no GPU" in (tmp_path / "auto" / ".logs" / "job.log").read_text()
    a, c = _files(tmp_path / "auto"), _files(tmp_path / "cpu")
    assert len(c) == 2 * len(FRAME_FILES) and a.keys() == c.keys() and [k for k in a if a[k] != c[k]] == []
    for root, requested in ((tmp_path / "auto", "auto"), (tmp_path / "cpu", "cpu")):
        for meta_path in root.glob("test/*/*/meta.json"):
            dev = json.loads(meta_path.read_text())["render_device"]
            assert dev["requested"] == requested and dev["type"] == "CPU" and dev["ground_truth"] == "CPU"
            assert (dev["warning"] is not None) == (requested == "auto")
    with pytest.raises(InputError, match="Cycles reports no OPTIX device"):
        render_frames(_specs(glb), tmp_path / "optix", device="optix", progress=False)
    assert not list((tmp_path / "optix").glob("test/*/*"))
