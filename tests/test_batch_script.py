"""The Blender batch entry script exits non-zero on any error (Blender itself would exit 0)."""
from __future__ import annotations

import subprocess
import sys

import pytest
import trimesh
from asset_fixtures import REPO

BATCH = REPO / "blender_addon" / "batch.py"


def _run(args, timeout=120):
    return subprocess.run([sys.executable, str(BATCH), *args], capture_output=True, text=True, timeout=timeout, cwd=str(REPO))


def _run_as_blender_would(args, timeout=120):
    """``blender -b -P batch.py -- ARGS``: the script sees Blender's argv and runs as __main__."""
    code = (f"import runpy, sys; sys.argv = ['blender', '-b', '--factory-startup', '-P', {str(BATCH)!r}, '--'] + {list(args)!r}; "
            f"runpy.run_path({str(BATCH)!r}, run_name='__main__')")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, cwd=str(REPO))


def test_unknown_job_and_no_job_exit_2():
    for args in ([], ["no-such-job"]):
        proc = _run(args)
        assert proc.returncode == 2 and "usage: batch.py JOB" in proc.stderr


def test_main_returns_usage_code_without_a_job():
    from blender_addon import batch

    assert batch.main(["batch.py"]) == 2
    assert batch.main(["blender", "-b", "-P", "batch.py", "--", "nope"]) == 2
    assert batch._script_args(["blender", "-b", "-P", "x.py", "--", "convert", "a", "b"]) == ["convert", "a", "b"]
    assert batch._script_args(["batch.py", "convert", "a"]) == ["convert", "a"]


@pytest.mark.blender
@pytest.mark.parametrize("runner", [_run, _run_as_blender_would])
def test_job_exception_exits_1_with_one_error_line(tmp_path, runner):
    proc = runner(["convert", str(tmp_path / "missing.fbx"), str(tmp_path / "out.glb")])
    assert proc.returncode == 1
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("poseforge batch: error:")]
    assert len(errors) == 1 and "missing.fbx: file not found" in errors[0]
    assert not (tmp_path / "out.glb").exists()


@pytest.mark.blender
def test_bad_job_arguments_exit_nonzero(tmp_path):
    proc = _run(["convert"])  # argparse error inside the job → SystemExit(2)
    assert proc.returncode == 2 and "the following arguments are required" in proc.stderr
    proc = _run(["load-model", str(tmp_path), "nope"])  # no catalog.json
    assert proc.returncode == 1 and "cannot read catalog" in proc.stderr


@pytest.mark.blender
def test_successful_convert_exits_0_and_writes_glb(tmp_path):
    src = tmp_path / "box.obj"
    trimesh.creation.box((0.3, 0.2, 0.1)).export(src)
    proc = _run(["convert", str(src), str(tmp_path / "box.glb"), "--report", str(tmp_path / "r.json")])
    assert proc.returncode == 0, proc.stderr[-1500:]
    out = trimesh.load(str(tmp_path / "box.glb"), force="mesh")
    # Blender's OBJ importer (y up) and glTF exporter (y up) round-trip the axes
    assert abs(sorted(out.extents)[0] - 0.1) < 1e-6 and abs(out.extents[0] - 0.3) < 1e-6 and abs(out.extents[1] - 0.2) < 1e-6
