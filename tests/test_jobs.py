"""The job runner: resume after a kill, determinism across worker counts, retry of a
failing frame, restart of a dying worker, backend selection (Ray faked), progress."""
from __future__ import annotations

import io
import json
import os
import sys
import types
from pathlib import Path

import pytest
from kill_helpers import run_and_kill
from spec_fixtures import make_glb, make_spec

from pipeline.core.errors import InputError
from pipeline.jobs import Progress, make_backend, render_frames
from pipeline.jobs.backends import import_ray
from pipeline.scene.raw_frame import read_raw_frame

REPO = Path(__file__).resolve().parents[1]
N_FRAMES = 6
GT_FILES = ("spec.json", "gt.exr", "amodal/1.exr", "amodal/2.exr", "amodal/3.exr", "rgb.png")


def _specs(glb, n=N_FRAMES):
    return [make_spec(im_id=i, glb=glb, samples=1, width=96, height=72, fx=115, fy=105, cx=50.2, cy=33.1)
            for i in range(n)]


def _frame_bytes(root: Path) -> dict:
    out = {}
    for frame in sorted((root / "test").glob("*/*")):
        for name in GT_FILES:
            out[f"{frame.relative_to(root)}/{name}"] = (frame / name).read_bytes()
    return out


@pytest.fixture(scope="module")
def glb(tmp_path_factory):
    return make_glb(tmp_path_factory.mktemp("catalog") / "models" / "lpart" / "model.glb")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, glb):
    """An uninterrupted run with one worker."""
    root = tmp_path_factory.mktemp("ref")
    summary = render_frames(_specs(glb), root, workers=1, progress=False)
    assert summary.ok and summary.rendered == N_FRAMES and summary.skipped == 0
    return root


@pytest.mark.blender
def test_two_workers_equal_one_worker(reference, glb, tmp_path):
    summary = render_frames(_specs(glb), tmp_path, workers=2, progress=False)
    assert summary.ok and summary.rendered == N_FRAMES and {w for w, _, _ in summary.rss} == {0, 1}
    ref, two = _frame_bytes(reference), _frame_bytes(tmp_path)
    assert len(ref) == N_FRAMES * len(GT_FILES) and ref.keys() == two.keys()
    assert [k for k in ref if ref[k] != two[k]] == []
    assert not (tmp_path / ".tmp").exists()
    assert summary.seconds["render"] > 0 and summary.wall_s > 0


_KILL_SCRIPT = """
from pathlib import Path
from test_jobs import _specs
from pipeline.jobs import render_frames
render_frames(_specs(Path({glb!r})), {root!r}, workers=1, progress=False)
"""


@pytest.mark.blender
def test_killed_job_resumes_to_the_same_frames(reference, glb, tmp_path):
    root = tmp_path / "raw"
    run_and_kill(_KILL_SCRIPT.format(glb=str(glb), root=str(root)), root, "test/*/*/meta.json", 2)
    done = list(root.glob("test/*/*"))
    assert 2 <= len(done) < N_FRAMES
    for frame in done:  # every published folder is complete
        assert (frame / "meta.json").is_file() and read_raw_frame(frame).depth.shape == (72, 96)
    summary = render_frames(_specs(glb), root, workers=1, progress=False)
    assert summary.ok and summary.skipped == len(done) and summary.rendered == N_FRAMES - len(done)
    assert _frame_bytes(root) == _frame_bytes(reference)
    assert not (root / ".tmp").exists()


@pytest.mark.blender
def test_stale_frame_of_another_spec_is_rerendered(reference, glb, tmp_path):
    specs = _specs(glb, 2)
    assert render_frames(specs, tmp_path, progress=False).rendered == 2
    specs[1]["render"]["seed"] = 99
    summary = render_frames(specs, tmp_path, progress=False)
    assert summary.skipped == 1 and summary.rendered == 1
    assert json.loads((tmp_path / "test/000001/000001/spec.json").read_text())["render"]["seed"] == 99


@pytest.mark.blender
def test_failing_frame_retried_once_then_reported(glb, tmp_path):
    specs = _specs(glb, 4)
    specs[1]["objects"][-1]["mesh_path"] = str(tmp_path / "gone.glb")
    summary = render_frames(specs, tmp_path / "raw", workers=2, progress=False)
    assert summary.rendered == 3 and summary.retried == 1
    assert [f.to_dict() for f in summary.failures] == [
        {"key": "test/000001/000001", "attempts": 2,
         "error": f"FileNotFoundError: {tmp_path / 'gone.glb'}: catalog model not found"}]
    assert sorted(p.name for p in (tmp_path / "raw/test/000001").iterdir()) == ["000000", "000002", "000003"]


@pytest.mark.blender
def test_dying_worker_is_restarted(reference, glb, tmp_path):
    """A worker that crashes on every third request: each crash costs one retry, the
    restarted worker carries on, and the frames equal the reference."""
    summary = render_frames(_specs(glb), tmp_path, workers=1, progress=False,
                            env={"POSEFORGE_WORKER_DIE_AFTER": "2"})
    assert summary.ok and summary.rendered == N_FRAMES
    assert summary.worker_restarts == 2 and summary.retried == 2
    assert _frame_bytes(tmp_path) == _frame_bytes(reference)
    assert "exited with code 3" not in json.dumps(summary.to_dict()["failures"])


def test_backend_selection_without_ray(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    with pytest.raises(InputError, match=r"pip install 'poseforge\[cluster\]'"):
        import_ray()
    with pytest.raises(InputError, match="needs the 'ray' package"):
        make_backend("ray", 2, None, None)
    with pytest.raises(InputError, match="unknown backend 'slurm'"):
        make_backend("slurm", 2, None, None)
    assert make_backend("local", 2, None, None).name == "local"


class _FakeRef:
    def __init__(self, fn, args):
        self.fn, self.args = fn, args


def _fake_ray_module():
    """Just enough of Ray's API (remote actors, wait, get) to run the Ray backend's driver
    logic in-process; calls run when fetched."""
    ray = types.ModuleType("ray")
    ray.calls = []
    ray._initialized = False

    def remote(cls):
        class Handle:
            def __init__(self, *a):
                self._obj = cls(*a)

            def __getattr__(self, name):
                method = getattr(self._obj, name)
                return types.SimpleNamespace(remote=lambda *args: _FakeRef(method, args))

        return types.SimpleNamespace(remote=lambda *a: Handle(*a))

    ray.remote = remote
    ray.is_initialized = lambda: ray._initialized
    ray.init = lambda **kw: setattr(ray, "_initialized", True)
    ray.wait = lambda refs, num_returns=1, timeout=None: (refs[:num_returns], refs[num_returns:])

    def get(ref):
        if isinstance(ref, list):  # as Ray's: a list of refs gives a list of values
            return [get(r) for r in ref]
        ray.calls.append(ref.fn.__name__)
        return ref.fn(*ref.args)

    ray.get = get
    return ray


@pytest.mark.blender
def test_ray_backend_runs_the_same_frame_function(reference, glb, tmp_path, monkeypatch):
    fake = _fake_ray_module()
    monkeypatch.setitem(sys.modules, "ray", fake)
    summary = render_frames(_specs(glb, 3), tmp_path, workers=2, backend="ray", progress=False)
    assert summary.ok and summary.rendered == 3 and fake._initialized
    assert fake.calls.count("render") == 3 and fake.calls.count("close") == 2
    ref = {k: v for k, v in _frame_bytes(reference).items() if k.split("/")[2] in ("000000", "000001", "000002")}
    assert _frame_bytes(tmp_path) == ref


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_and_log_lines():
    tty = _Tty()
    bar = Progress(4, stream=tty)
    bar.update(1)
    bar.update(3, 1)
    text = tty.getvalue()
    assert text.startswith("\rrender [") and "4/4, 1 failed" in text and text.endswith("\n") and "ETA" in text
    log = io.StringIO()
    p = Progress(10, stream=log, log_every_s=3600)
    for i in range(1, 11):
        p.update(i)
    lines = log.getvalue().splitlines()
    assert lines[0].startswith("render: 1/10 frames") and lines[-1].startswith("render: 10/10 frames")
    assert len(lines) == 2 and "\r" not in log.getvalue()


def test_workers_that_cannot_start_stop_the_job(tmp_path):
    from pipeline.core.errors import PoseforgeError

    specs = [make_spec(im_id=i, samples=1) for i in range(5)]
    with pytest.raises(PoseforgeError, match=r"cannot start a Blender worker \(/nonexistent/blender\)"):
        render_frames(specs, tmp_path, blender="/nonexistent/blender", progress=False)
    assert not list(tmp_path.glob("test/*/*"))


def test_worker_commands():
    from pipeline.jobs import worker_command, worker_env

    batch = str(REPO / "blender_addon" / "batch.py")
    assert worker_command() == [sys.executable, batch, "worker"]
    assert worker_command("/opt/blender/blender", threads=3) == [
        "/opt/blender/blender", "-b", "--factory-startup", "-P", batch, "--", "worker", "--threads", "3"]
    env = worker_env("/opt/blender/blender")
    assert str(REPO) in env["POSEFORGE_EXTRA_SYS_PATH"].split(os.pathsep)
    assert worker_env(None, {"POSEFORGE_WORKER_DIE_AFTER": "4"})["POSEFORGE_WORKER_DIE_AFTER"] == "4"


def test_cpu_slices_are_disjoint_and_cover_the_cpus():
    from pipeline.jobs.backends import cpu_slice

    cpus = [0, 1, 2, 3, 4, 5, 6]
    slices = [cpu_slice(i, 3, cpus) for i in range(3)]
    assert slices == [{0, 1}, {2, 3, 4}, {5, 6}]
    assert cpu_slice(0, 1, cpus) is None          # one worker: no pinning
    assert cpu_slice(0, 8, cpus) is None          # more workers than CPUs: no pinning


@pytest.mark.blender
@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2, reason="needs 2 CPUs")
def test_local_workers_are_pinned_to_their_own_cpus(tmp_path):
    from pipeline.jobs.backends import new_worker as _make_worker
    from pipeline.jobs.worker_process import worker_command, worker_env

    cpus = sorted(os.sched_getaffinity(0))
    workers = [_make_worker(i, worker_command(None, 1), worker_env(), str(tmp_path), 60.0, pin_workers=2) for i in range(2)]
    try:
        for w in workers:
            w.start()
        seen = [os.sched_getaffinity(w.proc.pid) for w in workers]
        assert seen[0].isdisjoint(seen[1]) and seen[0] | seen[1] == set(cpus)
    finally:
        for w in workers:
            w.close()


@pytest.mark.blender
def test_real_ray_cluster_renders_the_same_frames(reference, glb, tmp_path):
    """A local Ray instance (Ray's own scheduler, actors and object store) renders frames
    byte-identical to the local backend's."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    try:
        summary = render_frames(_specs(glb, 3), tmp_path, workers=2, backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert summary.ok and summary.rendered == 3
    ref = {k: v for k, v in _frame_bytes(reference).items() if k.split("/")[2] in ("000000", "000001", "000002")}
    assert _frame_bytes(tmp_path) == ref


def test_summary_types_write_the_render_summary_json_layout():
    """The typed job summary and run summary serialize to the ``render_summary.json``
    layout: these keys, in this order, failures and frames as plain rows."""
    from pipeline.jobs.runner import FrameFailure, FrameTiming, RenderSummary
    from pipeline.jobs.scene_writer import OverlapReport, SceneWriteError
    from pipeline.jobs.summary import RunSummary, SecondsPerImage, WallTimes, job_digest

    fail = FrameFailure("test/000001/000002", "boom", 2)
    frames = [FrameTiming("test/000001/000000", 0, 0.5, 0.1, 0.3, 0.05),
              FrameTiming("test/000001/000001", 1, 1.5, 0.2, 1.1, 0.07)]
    job = RenderSummary(total=3, rendered=2, failures=[fail], rss=[(0, 1, 100.0), (1, 1, 140.0)], frames=frames)
    digest = job_digest(job)
    assert digest["failures"] == [{"key": "test/000001/000002", "error": "boom", "attempts": 2}]
    assert digest["worker_rss_mb"] == {"first": 100.0, "last": 140.0, "max": 140.0}
    assert [f["key"] for f in digest["slowest_frames"]] == ["test/000001/000001", "test/000001/000000"]
    assert list(digest["slowest_frames"][0]) == ["key", "worker", "seconds", "build", "render", "write"]
    assert "frames" not in digest and "rss" not in digest and digest["ok"] is False
    json.dumps(digest)  # plain JSON all the way down

    overlap = OverlapReport(1, 0.25, {"writing": 0.2, "images": 4}, (SceneWriteError(2, "OSError: disk"),))
    run = RunSummary(images_planned=4, images_rendered=2, images_skipped=1, images_written=3, render_failures=[fail],
                     failed_frames=[], missing_frames=["test/000001/000003"], unreachable_visibility=0,
                     missed_visibility=1, seconds_per_image=SecondsPerImage(0.01, 0.5, 0.6, 0.02, 0.03),
                     wall_s=WallTimes(0.1, 2.0, 0.5, 2.7), render_job=digest, workers=2, backend="local",
                     render_device=job.device, warnings=["w"], overlap=overlap.to_dict())
    d = run.to_dict()
    assert list(d) == ["images_planned", "images_rendered", "images_skipped", "images_written", "render_failures",
                       "failed_frames", "missing_frames", "unreachable_visibility", "missed_visibility",
                       "seconds_per_image", "wall_s", "render_job", "workers", "backend", "render_device",
                       "warnings", "overlap"]
    assert d["render_failures"] == [{"key": "test/000001/000002", "error": "boom", "attempts": 2}]
    assert d["seconds_per_image"] == {"planning": 0.01, "rendering": 0.5, "rendering_wall": 0.6,
                                      "annotating": 0.02, "writing": 0.03}
    assert d["wall_s"] == {"planning": 0.1, "rendering": 2.0, "dataset": 0.5, "total": 2.7}
    assert d["overlap"] == {"scenes_written": 1, "seconds": 0.25, "timing_s": {"writing": 0.2, "images": 4},
                            "errors": [{"scene_id": 2, "error": "OSError: disk"}]}
    assert not run.complete  # a render failure and a missing frame
    json.loads(json.dumps(d))
