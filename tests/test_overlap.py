"""Writing overlaps rendering: the BOP files of a finished scene appear while another
scene is still rendering, and the dataset equals one written after rendering."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from benchmark_fixtures import make_catalog, stand_in_renderer
from benchmark_fixtures import run_render_cli as run_cli

from pipeline.bop.writer import MARKER_FILE
from pipeline.commands import render

ARGS = ["--views", "2", "--candidates", "40", "--visibility", "1,0.5", "--resolution", "96x72", "--samples", "1",
        "--denoiser", "none", "--quiet"]


def _dataset_files(out: Path) -> dict:
    """Bytes of every scene file (images, JSON, marker) of the dataset."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted((out / "test").rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    return make_catalog(tmp_path_factory.mktemp("catalog"), names=("lpart", "crate")).root


def test_scene_files_appear_while_another_scene_renders(catalog, tmp_path, monkeypatch):
    out = tmp_path / "overlap"
    marker = out / "test" / "000001" / MARKER_FILE
    # Scene 2 renders only once scene 1's completion marker (written last) is on disk.
    monkeypatch.setenv("POSEFORGE_FAKE_HOLD_SCENE", "2")
    monkeypatch.setenv("POSEFORGE_FAKE_HOLD_FOR", str(marker))
    argv = ["render", "benchmark", "--catalog", str(catalog), "--out", str(out), "--blender",
            stand_in_renderer(tmp_path), *ARGS]
    assert run_cli(argv) == 0
    held = [json.loads(p.read_text()) for p in sorted((out / ".poseforge" / "raw" / "test" / "000002").glob("*/meta.json"))]
    assert len(held) == 4 and all(m["held_until_seen"] for m in held)
    # Every BOP file of scene 1 was on disk before its marker, so before scene 2 rendered.
    scene1 = out / "test" / "000001"
    assert sorted(p.name for p in (scene1 / "rgb").iterdir()) == [f"{i:06d}.png" for i in range(4)]
    summary = json.loads((out / render.SUMMARY_FILE).read_text())
    assert summary["overlap"]["scenes_written"] == 2 and summary["overlap"]["errors"] == []
    assert summary["images_written"] == 8

    # Written after rendering (no writer processes): the same files, byte for byte.
    monkeypatch.delenv("POSEFORGE_FAKE_HOLD_SCENE")
    after = tmp_path / "after"
    argv_after = ["render", "benchmark", "--catalog", str(catalog), "--out", str(after), "--blender",
                  stand_in_renderer(tmp_path), "--writers", "0", *ARGS]
    assert run_cli(argv_after) == 0
    a, b = _dataset_files(out), _dataset_files(after)
    assert len(a) > 40 and a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []
    for name in ("dataset.json", "test_targets_bop19.json", "camera.json", "models/models_info.json"):
        assert (out / name).read_bytes() == (after / name).read_bytes(), name
    assert json.loads((out / "dataset.json").read_text())["render_device"] == ["CPU fake"]


def _explode(plan, raw_root, out_dir, **kw):
    raise RuntimeError("boom")


def test_a_failing_writer_task_is_reported_and_its_scene_left_unmarked(catalog, tmp_path):
    """A scene whose early write fails keeps no marker (the final pass writes it)."""
    from benchmark_fixtures import small_overrides

    from pipeline.jobs.scene_writer import SceneWriterPool
    from pipeline.planning.benchmark import plan_benchmark

    plan = plan_benchmark(catalog, overrides=small_overrides(n_views=1, **{"visibility.levels": [1.0]}))
    pool = SceneWriterPool(_explode, plan, tmp_path / "raw", tmp_path / "out", processes=1)
    pool.submit("test", 1)
    pool.submit("test", 99)     # not a scene of the plan: ignored
    pool.submit("train", 2)     # another split: ignored
    res = pool.join()
    assert res.scenes_written == 0 and [e.scene_id for e in res.errors] == [1]
    assert "RuntimeError: boom" in res.errors[0].error
    assert not (tmp_path / "out" / "test" / "000001" / MARKER_FILE).exists()


def _die(plan, raw_root, out_dir, **kw):
    os._exit(3)  # a writer process that dies (killed, out of memory): the pool breaks


def test_a_dead_writer_process_leaves_its_scenes_to_the_final_pass(catalog, tmp_path):
    """Once a writer process dies the pool is broken: every scene submitted then is an
    error (left unmarked for the final pass), never an exception stopping the job."""
    import time

    from benchmark_fixtures import small_overrides

    from pipeline.jobs.scene_writer import SceneWriterPool
    from pipeline.planning.benchmark import plan_benchmark

    plan = plan_benchmark(catalog, overrides=small_overrides(n_views=1, **{"visibility.levels": [1.0]}))
    pool = SceneWriterPool(_die, plan, tmp_path / "raw", tmp_path / "out", processes=1)
    pool.submit("test", 1)
    deadline = time.time() + 60
    while not pool.errors and time.time() < deadline:  # the death is seen by the pool's own thread
        time.sleep(0.05)
    pool.submit("test", 2)
    res = pool.join()
    assert res.scenes_written == 0 and sorted(e.scene_id for e in res.errors) == [1, 2]
    assert all("BrokenProcessPool" in e.error for e in res.errors)
    assert not list((tmp_path / "out").glob("test/*/" + MARKER_FILE))
