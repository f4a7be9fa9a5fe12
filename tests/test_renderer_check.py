"""A render without a usable Blender fails before planning, in one line: no bpy in this
Python (``pip install poseforge`` without ``[blender]``), a ``--blender`` that does not
exist, and a real Blender binary older than 4.2 (Debian 12 ships 3.4.1), whose worker
would otherwise die deep inside a job."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from benchmark_fixtures import make_catalog

from pipeline.cli import main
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
    monkeypatch.setattr(worker_process.importlib.util, "find_spec",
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
