"""A render without a usable Blender fails before planning, in one line: no bpy in this
Python (``pip install poseforge`` without ``[blender]``), a ``--blender`` that does not
exist, and a real Blender binary older than 4.2 (Debian 12 ships 3.4.1), whose worker
would otherwise die deep inside a job."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from benchmark_fixtures import make_catalog

from pipeline.cli import main
from pipeline.core.blender_jobs import REPO_ROOT, BatchJobError, run_batch_job
from pipeline.jobs import worker_process
from pipeline.jobs.worker_process import WorkerProcess, WorkerStartError, worker_command, worker_env

ARGS = ["--views", "1", "--candidates", "20", "--visibility", "1", "--resolution", "32x24", "--samples", "1",
        "--denoiser", "none", "--quiet"]


def _render(catalog: Path, out: Path, *extra: str) -> int:
    return main(["render", "benchmark", "--catalog", str(catalog), "--out", str(out), *ARGS, *extra])


def _old_blender(tmp_path: Path, version=(3, 4, 1)) -> str:
    """A stand-in Blender binary of ``version``: a ``bpy`` whose ``app`` reports it, and a
    launcher that runs ``-P script -- args`` the way Blender does."""
    stub = tmp_path / "old_blender_python" / "bpy"
    stub.mkdir(parents=True)
    (stub / "__init__.py").write_text(textwrap.dedent(f"""\
        import types
        app = types.SimpleNamespace(version={tuple(version)!r}, version_string={".".join(map(str, version))!r},
                                    binary_path="/usr/bin/blender")
        """))
    exe = tmp_path / "blender"
    exe.write_text(textwrap.dedent(f"""\
        #!{sys.executable}
        import os, runpy, sys
        argv = sys.argv[1:]
        script = argv[argv.index("-P") + 1]
        sys.path.insert(0, {str(stub.parent)!r})
        sys.argv = [script] + argv[argv.index("--") + 1:]
        runpy.run_path(script, run_name="__main__")
        """))
    exe.chmod(0o755)
    return str(exe)


def test_no_bpy_fails_before_planning(tmp_path, monkeypatch, capsys):
    catalog = make_catalog(tmp_path / "catalog", names=("crate",)).root
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "bpy" else real_find_spec(name, *a))
    assert _render(catalog, tmp_path / "out") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bpy is not importable in this Python" in err[0], err
    assert "poseforge[blender]" in err[0] and "--blender PATH" in err[0]
    assert not (tmp_path / "out" / ".poseforge" / "plan.json").exists()  # nothing was planned


def test_missing_blender_binary_is_one_line(tmp_path, capsys):
    catalog = make_catalog(tmp_path / "catalog", names=("crate",)).root
    assert _render(catalog, tmp_path / "out", "--blender", str(tmp_path / "no-blender")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"poseforge render: error: {tmp_path / 'no-blender'}: no such Blender executable (--blender)"]


def test_old_blender_worker_says_which_version(tmp_path):
    blender = _old_blender(tmp_path)
    worker = WorkerProcess(worker_command(blender), tmp_path / "worker.log", env=worker_env(blender), start_timeout_s=60)
    with pytest.raises(WorkerStartError) as e:
        worker.start()
    message = str(e.value)
    assert "\n" not in message
    assert message.startswith("Blender worker did not start: needs Blender >= 4.2, found 3.4.1 (/usr/bin/blender)"), message
    worker.close()


def test_old_blender_render_is_one_line(tmp_path, capsys):
    catalog = make_catalog(tmp_path / "catalog", names=("crate",)).root
    assert _render(catalog, tmp_path / "out", "--blender", _old_blender(tmp_path)) != 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "needs Blender >= 4.2, found 3.4.1" in err[0], err


def test_supported_versions_pass_the_check(tmp_path):
    # 4.2.0 is the oldest accepted: its worker gets past the check (and fails later here,
    # on the stub bpy, with another reason)
    blender = _old_blender(tmp_path, version=(4, 2, 0))
    done = subprocess.run(worker_command(blender), env=worker_env(blender), capture_output=True, text=True,
                          timeout=60, cwd=str(worker_process.REPO_ROOT))
    assert "needs Blender" not in done.stderr and done.returncode != 0


# --- one-shot batch jobs (convert, physics): one launcher, one error -----------------------
def _fake_blender(tmp_path: Path, body: str) -> str:
    """A stand-in Blender binary running ``body`` (Python) with ``argv`` = the job's args."""
    exe = tmp_path / "fake_blender"
    exe.write_text(f"#!{sys.executable}\nimport os, sys, time\nargv = sys.argv[sys.argv.index('--') + 1:]\n{body}\n")
    exe.chmod(0o755)
    return str(exe)


def test_batch_job_runs_in_the_package_folder_with_the_repo_importable(tmp_path):
    out = tmp_path / "seen.txt"
    blender = _fake_blender(tmp_path, "open(argv[1], 'w').write(os.getcwd() + '\\n' + argv[0] + '\\n' + "
                                      "os.environ['POSEFORGE_EXTRA_SYS_PATH'])")
    proc = run_batch_job("physics", [out], blender, timeout_s=60, outputs=[out])
    assert proc.returncode == 0
    cwd, job, extra = out.read_text().splitlines()
    assert Path(cwd) == REPO_ROOT and job == "physics" and str(REPO_ROOT) in extra.split(os.pathsep)


def test_batch_job_failures_are_one_error_with_the_jobs_own_line(tmp_path):
    with pytest.raises(BatchJobError) as e:   # the job's "poseforge batch: error:" line, not the traceback
        run_batch_job("physics", ["x"], _old_blender(tmp_path), timeout_s=60)
    assert e.value.kind == "failed" and e.value.job == "physics"
    assert e.value.reason == "needs Blender >= 4.2, found 3.4.1 (/usr/bin/blender)"
    assert str(e.value) == "Blender physics job failed: needs Blender >= 4.2, found 3.4.1 (/usr/bin/blender)"
    with pytest.raises(BatchJobError) as e:   # no such program
        run_batch_job("convert", ["a", "b"], str(tmp_path / "no-blender"), timeout_s=60)
    assert e.value.kind == "not-started" and e.value.program == str(tmp_path / "no-blender") and "\n" not in str(e.value)
    with pytest.raises(BatchJobError) as e:   # a job that hangs is killed
        run_batch_job("physics", [], _fake_blender(tmp_path, "time.sleep(60)"), timeout_s=1)
    assert e.value.kind == "timeout" and e.value.reason == "took longer than 1 s"
    with pytest.raises(BatchJobError) as e:   # Blender exits 0 after a script error: the missing output says so
        run_batch_job("convert", [], _fake_blender(tmp_path, "print('Error: boom', file=sys.stderr)"), timeout_s=60,
                      outputs=[tmp_path / "out.glb"])
    assert e.value.kind == "failed" and e.value.reason == f"exited 0 without writing {tmp_path / 'out.glb'} (Error: boom)"
    with pytest.raises(BatchJobError) as e:   # no batch line: the last line said
        run_batch_job("convert", [], _fake_blender(tmp_path, "print('first', file=sys.stderr); print('last', "
                                                             "file=sys.stderr); sys.exit(4)"), timeout_s=60)
    assert e.value.reason == "last"
    with pytest.raises(BatchJobError) as e:   # silent failure: its exit code
        run_batch_job("convert", [], _fake_blender(tmp_path, "sys.exit(5)"), timeout_s=60)
    assert e.value.reason == "exit code 5"


def test_physics_job_failure_is_the_jobs_line_and_caches_nothing(tmp_path):
    from pipeline.planning.physics import settle

    request = {"key": "s/0", "floor_half_m": 5.0,
               "objects": [{"id": 1, "T_start": np.eye(4).tolist(), "parts": [np.eye(3).tolist()]}]}
    with pytest.raises(BatchJobError) as e:
        settle([request], tmp_path / "cache", blender=_old_blender(tmp_path))
    assert str(e.value) == "Blender physics job failed: needs Blender >= 4.2, found 3.4.1 (/usr/bin/blender)"
    assert not list((tmp_path / "cache").glob("*.json"))
