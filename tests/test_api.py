"""The library API (``pipeline.api``): the README's Python example run as written, the
configs the CLI builds, the guard against scripts re-imported by spawn workers, and a
new job backend added as one class and one registration (runner and CLI untouched)."""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from benchmark_fixtures import make_catalog, stand_in_renderer
from benchmark_fixtures import run_render_cli as run_cli

from pipeline import api
from pipeline.api.guard import NO_MAIN_GUARD
from pipeline.api.render import SUMMARY_FILE
from pipeline.bop.validate import validate_dataset
from pipeline.commands import render
from pipeline.core.errors import InputError
from pipeline.core.registry import Entry
from pipeline.jobs.backends import BACKENDS, BackendOptions, NoOptions, PoolRequest
from pipeline.jobs.devices import DeviceChoice
from pipeline.jobs.local_backend import LocalBackend
from pipeline.jobs.ray_backend import RayOptions

REPO = Path(__file__).resolve().parents[1]


def readme_python_example() -> str:
    """The first ``python`` code block of the README's "Python API" section."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "no python block in the README's Python API section"
    return match.group(1)


def _run_script(code: str, cwd: Path, timeout_s: float = 600.0) -> subprocess.CompletedProcess:
    script = cwd / "example.py"
    script.write_text(code, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, str(script)], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout_s)


@pytest.mark.blender
def test_readme_python_example_runs_as_written(tmp_path):
    code = readme_python_example()
    assert len(code.strip().splitlines()) <= 20 and 'if __name__ == "__main__":' in code
    proc = _run_script(code, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert NO_MAIN_GUARD not in proc.stderr
    line = proc.stdout.strip().splitlines()[-1]
    m = re.fullmatch(r"(\d+) images: IoU@25 ([\d.]+), Acc@15deg ([\d.]+)", line)
    assert m, line

    work = tmp_path / "build" / "api-example"
    samples = json.loads((work / "samples" / "samples.json").read_text())
    # The catalog holds every sample with the category samples.json gives it.
    records = json.loads((work / "catalog" / "catalog.json").read_text())["records"].values()
    by_stem = {Path(r["source_path"]).stem: r for r in records}
    assert sorted(by_stem) == sorted(samples)
    assert {k: by_stem[k]["category"] for k in samples} == {k: v["category"] for k, v in samples.items()}
    # One view at two visibility levels per object, re-counted on disk and checked
    # against the models by the independent validator.
    dataset = work / "dataset"
    rgb = sorted(dataset.glob("test/*/rgb/*.png"))
    assert int(m.group(1)) == len(rgb) == 2 * len(samples)
    report = validate_dataset(dataset)
    assert report.ok, report.summary()
    run = json.loads((dataset / SUMMARY_FILE).read_text())
    assert run["overlap"]["errors"] == [] and run["overlap"]["scenes_written"] == len(samples)
    # The printed scores are the ones written, and every GT instance was scored with a prediction.
    results = json.loads((work / "eval" / "results.json").read_text())["noisy-oracle"]["summary"]
    assert m.group(2) == f"{results['iou']['all']['iou25']:.2f}" and m.group(3) == f"{results['acc_15deg']:.2f}"
    instances = json.loads((work / "eval" / "instances_noisy-oracle.json").read_text())
    n_gt = sum(len(v) for p in dataset.glob("test/*/scene_gt.json") for v in json.loads(p.read_text()).values())
    assert len(instances) == n_gt and all(r["has_prediction"] for r in instances)


_UNGUARDED = """
import multiprocessing
from pipeline import api

api.write_samples("samples")
child = multiprocessing.get_context("spawn").Process(target=print, args=("child ran",))
child.start()
child.join()
print("child exit code", child.exitcode)
"""
_GUARDED = """
import multiprocessing
from pipeline import api

if __name__ == "__main__":
    api.write_samples("samples")
    child = multiprocessing.get_context("spawn").Process(target=print, args=("child ran",))
    child.start()
    child.join()
    print("child exit code", child.exitcode)
"""


def test_a_script_without_main_guard_is_refused_in_spawn_workers(tmp_path):
    """The spawn child re-runs the unguarded script: its first poseforge call stops it
    with one line (not a second ingest or render beside the real one)."""
    proc = _run_script(_UNGUARDED, tmp_path, timeout_s=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "child exit code 1" in proc.stdout and "child ran" not in proc.stdout
    assert NO_MAIN_GUARD in proc.stderr and (tmp_path / "samples" / "samples.json").is_file()
    proc = _run_script(_GUARDED, tmp_path, timeout_s=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "child ran" in proc.stdout and "child exit code 0" in proc.stdout and NO_MAIN_GUARD not in proc.stderr


def _parse(argv):
    parser = argparse.ArgumentParser(prog="poseforge")
    render.add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_cli_flags_become_the_configs_the_api_takes():
    args = _parse(["render", "benchmark", "--catalog", "c", "--out", "o", "--views", "3", "--visibility", "1,0.6",
                   "--resolution", "320x240", "--seed", "5", "--depth", "parametric", "--objects", "mug, box",
                   "--workers", "2", "--device", "auto", "--writers", "0", "--backend", "ray",
                   "--ray-address", "head:6379", "--ray-num-cpus", "2"])
    config = render.benchmark_config(args)
    assert config == api.BenchmarkConfig(views=3, visibility=[1.0, 0.6], resolution=[320, 240], seed=5,
                                         depth="parametric", objects=["mug", "box"])
    assert config.overrides() == render.template_overrides(args)
    assert list(config.overrides())[:3] == ["views.n_views", "views.n_candidates", "visibility.levels"]
    job = render.job_config(args)
    assert (job.workers, job.device, job.writers, job.backend) == (2, "auto", 0, "ray")
    assert RayOptions.parse(job.backend_options) == RayOptions(address="head:6379", num_cpus=2.0)
    dr = render.dr_config(_parse(["render", "dr", "--catalog", "c", "--out", "o", "--scenes", "2", "--pool", "3"]))
    assert dr.overrides()["scenes_per_object"] == 2 and dr.overrides()["variants.pool"] == 3
    assert api.DRConfig(extra={"views.min_distance_m": 0.0}).overrides()["views.min_distance_m"] == 0.0


def test_bad_config_values_name_the_field():
    for make, field in ((lambda: api.BenchmarkConfig(views=0), "views"),
                        (lambda: api.BenchmarkConfig(visibility=[1.0, 1.5]), "visibility"),
                        (lambda: api.BenchmarkConfig(resolution=(64,)), "resolution"),
                        (lambda: api.BenchmarkConfig(objects="mug"), "objects"),
                        (lambda: api.DRConfig(placement="stacked"), "placement"),
                        (lambda: api.DRConfig(variants=-1), "variants"),
                        (lambda: api.JobConfig(device="vulkan"), "device"),
                        (lambda: api.JobConfig(workers=0), "workers"),
                        (lambda: api.IngestConfig(category="mug", categories="c.json"), "categor")):
        with pytest.raises(InputError, match=field):
            make()
    with pytest.raises(InputError, match=r"unknown backend option adress \(known: address, num_cpus, num_gpus\)"):
        RayOptions.parse({"adress": "head"})
    with pytest.raises(InputError, match="RayOptions given where NoOptions"):
        NoOptions.parse(RayOptions())


def test_cli_refuses_options_of_another_backend_and_from_dataset_with_recipe_flags(tmp_path):
    with pytest.raises(InputError, match="--ray-address is an option of --backend ray, not of --backend local"):
        run_cli(["render", "benchmark", "--catalog", "c", "--out", str(tmp_path), "--ray-address", "x"])
    with pytest.raises(InputError, match="from_dataset re-renders the recorded recipe and objects; drop seed, views"):
        api.render_benchmark("c", tmp_path, api.BenchmarkConfig(from_dataset="d.json", views=2, seed=1),
                             api.JobConfig(blender=stand_in_renderer(tmp_path)))


# --- a new backend: one class, one registration -----------------------------------------
@dataclasses.dataclass(frozen=True)
class SerialOptions(BackendOptions):
    tag: str | None = dataclasses.field(default=None, metadata={"help": "a label the test reads back"})


class SerialBackend:
    """Every frame in the caller's thread on one worker: a backend the runner and the CLI
    have never heard of. Records what it was given."""

    name = "serial"
    options_class = SerialOptions
    seen: list = []

    @staticmethod
    def check_renderer(blender):
        LocalBackend.check_renderer(blender)

    @staticmethod
    def choose_device(device, probe):
        return DeviceChoice(device, "CPU")

    @classmethod
    def for_job(cls, request: PoolRequest, frame_fn, options=None):
        cls.seen.append((SerialOptions.parse(options), request))
        return cls(1, request.worker_factory(threads=1), frame_fn)

    def __init__(self, workers, make_worker, frame_fn):
        self.workers, self.make_worker, self.frame_fn, self.rss = 1, make_worker, frame_fn, []
        self._done: list = []

    def start(self):
        self.worker = self.make_worker(0)

    def submit(self, job):
        result = self.frame_fn(self.worker, job)
        result.worker = 0
        self._done.append((job, result))

    def next_result(self):
        return self._done.pop(0)

    def close(self):
        self.worker.close()


def _scene_files(out: Path) -> dict:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted((out / "test").rglob("*"))
            if p.is_file() and not p.name.startswith(".")}


def test_a_new_backend_is_a_class_and_one_registration(tmp_path, monkeypatch):
    monkeypatch.setitem(BACKENDS._entries, "serial", Entry("serial", SerialBackend, "frames in the caller's thread"))
    SerialBackend.seen.clear()
    catalog = make_catalog(tmp_path / "catalog", names=("lpart",)).root
    blender = stand_in_renderer(tmp_path)
    config = api.BenchmarkConfig(views=1, candidates=40, visibility=[1.0, 0.5], resolution=(64, 48), samples=1,
                                 denoiser="none", depth="ideal")
    local = api.render_benchmark(catalog, tmp_path / "local", config, api.JobConfig(blender=blender, quiet=True))
    serial = api.render_benchmark(catalog, tmp_path / "serial", config, api.JobConfig(
        blender=blender, backend="serial", backend_options={"tag": "api"}, quiet=True))
    # The CLI has the backend's flag without being told.
    assert run_cli(["render", "benchmark", "--catalog", str(catalog), "--out", str(tmp_path / "cli"),
                    "--blender", blender, "--views", "1", "--candidates", "40", "--visibility", "1,0.5",
                    "--resolution", "64x48", "--samples", "1", "--denoiser", "none", "--depth", "ideal",
                    "--backend", "serial", "--serial-tag", "cli", "--quiet"]) == 0
    assert local.complete and serial.complete and serial.summary.backend == "serial"
    # No device named: the recipes' default, auto (the backend chooses it).
    assert [(o.tag, r.frames, r.device.requested) for o, r in SerialBackend.seen] == [("api", 2, "auto"),
                                                                                        ("cli", 2, "auto")]
    ref = _scene_files(tmp_path / "local")
    assert len(ref) > 10
    assert _scene_files(tmp_path / "serial") == ref and _scene_files(tmp_path / "cli") == ref
