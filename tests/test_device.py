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


def test_the_default_device_is_auto():
    """No device named anywhere: ``auto`` (the shipped recipes, the job config, the job,
    the worker and the CLI flag all leave it to Cycles' report)."""
    import argparse
    import inspect

    from pipeline.api import JobConfig
    from pipeline.commands import render
    from pipeline.planning.benchmark import load_template
    from pipeline.planning.dr import load_dr_template

    assert normalize_device(None) == "auto" and JobConfig().device is None  # None: the recipe's render.device
    assert load_template()["render"]["device"] == "auto" and load_dr_template(None)["render"]["device"] == "auto"
    assert inspect.signature(render_frames).parameters["device"].default == "auto"
    parser = argparse.ArgumentParser()
    render.add_parser(parser.add_subparsers(dest="command"))
    for kind in ("benchmark", "dr"):  # the flag left out: the recipe's word
        assert parser.parse_args(["render", kind, "--catalog", "c", "--out", "o"]).device is None


@pytest.mark.blender
def test_no_gpu_is_said_once_for_a_run_of_two_workers_and_two_jobs(tmp_path, capfd, monkeypatch):
    """A DR run rendered in two jobs (one per scene) by two workers, the device left to
    its default: on a machine whose Cycles reports no GPU, exactly one line says the CPU
    is used — on the console, in the job log and in ``render_summary.json`` — and the
    ground truth equals a ``--device cpu`` run's, file for file."""
    if probe_devices(worker_command(), worker_env()):
        pytest.skip("this machine has a GPU: auto renders on it (bench/gpu_check.sh compares)")
    from benchmark_fixtures import run_render_cli
    from dr_fixtures import make_dr_catalog

    from pipeline.api.kinds import DRKind
    from pipeline.commands import render

    monkeypatch.setattr(DRKind, "chunk_images", 1)  # one render job per scene
    cat = make_dr_catalog(tmp_path / "catalog", names=("crate",))
    args = ["--objects", "crate", "--scenes", "2", "--views", "2", "--resolution", "64x48", "--samples", "1",
            "--denoiser", "none", "--pool", "1", "--workers", "2"]
    assert run_render_cli(["render", "dr", "--catalog", str(cat.root), "--out", str(tmp_path / "auto"), *args]) == 0
    said = [line for line in capfd.readouterr().err.splitlines() if "no GPU" in line]
    assert said == ["poseforge render: warning: device auto: Cycles reports no GPU (OptiX, CUDA, HIP, oneAPI, "
                    "Metal); rendering on the CPU"]
    summary = json.loads((tmp_path / "auto" / render.SUMMARY_FILE).read_text())
    assert summary["workers"] == 2 and summary["images_rendered"] == 4
    assert summary["warnings"] == [said[0].split("warning: ", 1)[1]]
    assert summary["render_device"]["requested"] == "auto" and summary["render_device"]["backend"] == "CPU"
    job_log = (tmp_path / "auto" / render.STATE_DIR / "raw" / ".logs" / "job.log").read_text()
    assert sum("no GPU" in line for line in job_log.splitlines()) == 1
    metas = sorted((tmp_path / "auto" / render.STATE_DIR / "raw").glob("train_pbr/*/*/meta.json"))
    assert len(metas) == 4 and all(json.loads(m.read_text())["render_device"]["requested"] == "auto" for m in metas)

    assert run_render_cli(["render", "dr", "--catalog", str(cat.root), "--out", str(tmp_path / "cpu"), *args,
                           "--device", "cpu", "--quiet"]) == 0
    assert "no GPU" not in capfd.readouterr().err
    gt = {}
    for run in ("auto", "cpu"):
        gt[run] = {str(p.relative_to(tmp_path / run)): p.read_bytes() for d in ("depth_gt", "mask", "mask_visib", "rgb")
                   for p in sorted((tmp_path / run).glob(f"train_pbr/*/{d}/*.png"))}
        gt[run].update({str(p.relative_to(tmp_path / run)): p.read_bytes()
                        for p in sorted((tmp_path / run).glob("train_pbr/*/scene_gt*.json"))})
    assert len(gt["auto"]) >= 4 * 4 and gt["auto"] == gt["cpu"]
