"""Shipped files (recipes, sensor profiles, the Blender batch script) are found through
the installed package, not the source tree: the build step copies them into
``pipeline/_data``, and a package laid out as a wheel installs it resolves everything
inside itself, from any working directory."""
from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.core.errors import InputError
from pipeline.core.resources import DATA_DIRS, batch_script, data_file

REPO = Path(__file__).resolve().parents[1]


def test_source_checkout_resolves_the_top_level_folders():
    assert data_file("scene_templates/benchmark.yaml") == REPO / "scene_templates" / "benchmark.yaml"
    assert data_file("configs/sensors/d415.yaml") == REPO / "configs" / "sensors" / "d415.yaml"
    assert batch_script() == REPO / "blender_addon" / "batch.py"
    with pytest.raises(InputError, match="not a shipped data folder"):
        data_file("tests/conftest.py")
    with pytest.raises(InputError, match="shipped file not found") as e:
        data_file("scene_templates/nope.yaml")
    assert "scene_templates/nope.yaml" in str(e.value)


def test_no_module_looks_for_the_source_tree():
    """Every shipped file goes through pipeline.core.resources: no ``parents[2] / "configs"``."""
    offenders = []
    for path in sorted((REPO / "pipeline").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        for m in re.finditer(r"__file__\)[^\n]*(parents?\b|dirname)[^\n]*", text):
            line = m.group(0)
            if any(d in line for d in DATA_DIRS) or "blender_addon" in line:
                offenders.append(f"{path.relative_to(REPO)}: {line}")
    assert offenders == []


def _build_like_a_wheel(target: Path) -> None:
    """Run setup.py's build step (the one ``pip wheel .`` runs) into ``target``."""
    from setuptools.dist import Distribution

    spec = importlib.util.spec_from_file_location("poseforge_setup", REPO / "setup.py")
    setup_module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(setup_module)  # defines the command; setup() runs only as __main__
    packages = sorted({".".join(p.relative_to(REPO).parent.parts) for p in REPO.glob("pipeline/**/__init__.py")}
                      | {".".join(p.relative_to(REPO).parent.parts) for p in REPO.glob("blender_addon/**/__init__.py")})
    dist = Distribution({"name": "poseforge", "packages": packages, "package_dir": {"": str(REPO)},
                         "script_name": str(REPO / "setup.py")})
    cmd = setup_module.BuildPyWithData(dist)
    cmd.build_lib = str(target)
    cmd.ensure_finalized()
    cmd.run()


def test_built_package_ships_and_resolves_its_data_from_anywhere(tmp_path):
    site = tmp_path / "site-packages"
    _build_like_a_wheel(site)
    for rel in ("scene_templates/benchmark.yaml", "scene_templates/dr.yaml", "configs/sensors/d415.yaml"):
        assert (site / "pipeline" / "_data" / rel).read_bytes() == (REPO / rel).read_bytes()
    probe = f"""
import json, sys
sys.path.insert(0, {str(site)!r})
import pipeline
from pipeline.planning.benchmark import DEFAULT_TEMPLATE, load_template
from pipeline.planning.dr import DEFAULT_TEMPLATE as DR_TEMPLATE
from pipeline.sensors.profile import DEFAULT_PROFILE, load_profile
from pipeline.jobs.worker_process import BATCH_SCRIPT, worker_command
load_template(); load_profile()
print(json.dumps({{"pipeline": pipeline.__file__, "template": str(DEFAULT_TEMPLATE), "dr": str(DR_TEMPLATE),
                  "profile": str(DEFAULT_PROFILE), "batch": str(BATCH_SCRIPT), "argv": worker_command()}}))
"""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = subprocess.run([sys.executable, "-c", probe], cwd=elsewhere, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    found = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("pipeline", "template", "dr", "profile", "batch"):
        assert found[key].startswith(str(site)), (key, found[key])
    assert found["argv"][1] == str(site / "blender_addon" / "batch.py")


def test_the_blender_extension_bundles_the_data_too(tmp_path):
    """The review UI's bundled pipeline wheel carries the recipes (the ring preview plans)."""
    import zipfile

    from blender_addon.build_extension import build_pipeline_wheel

    names = set(zipfile.ZipFile(build_pipeline_wheel(tmp_path)).namelist())
    assert {"pipeline/_data/scene_templates/benchmark.yaml", "pipeline/_data/configs/sensors/d415.yaml",
            "pipeline/core/resources.py"} <= names
