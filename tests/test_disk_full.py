"""A full output disk: every command that writes stops with one line naming the file it
could not write, saying the disk is full and that a re-run resumes; after space is freed
the same command finishes with files identical to a run that never ran out of space.

The disk is a real tiny filesystem (tmpfs, mounted by root as CI runs), filled by the
command's own writes at several points of the run, not a mocked ``write``."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from benchmark_fixtures import make_catalog, stand_in_renderer

from pipeline.assets.samples import write_samples
from pipeline.cli import main

RENDER_ARGS = ["--split", "all", "--views", "2", "--candidates", "40", "--visibility", "1,0.5",
               "--resolution", "96x72", "--samples", "1", "--denoiser", "none", "--quiet"]
#: Fractions of the finished output's size given to the full disk: it fills while planning,
#: rendering, writing scenes and writing the dataset files.
FILL_FRACTIONS = (0.02, 0.25, 0.6, 0.95)


@pytest.fixture
def small_disk(tmp_path):
    """``make(kib) -> Path``: a folder on its own tmpfs of that size, unmounted afterwards."""
    mounts: list[Path] = []

    def make(kib: int) -> Path:
        folder = tmp_path / f"disk{len(mounts)}"
        folder.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={max(kib, 8)}k", "tmpfs", str(folder)],
                              capture_output=True)
        if done.returncode:
            pytest.skip(f"a tmpfs mount needs root: {done.stderr.decode().strip()}")
        mounts.append(folder)
        return folder

    yield make
    for folder in mounts:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def _files(root: Path, exclude=("render_summary.json", "report.json", "report.md", "failures.json")) -> dict:
    """Bytes of every finished file below ``root`` except run records (timings) and the
    resume state (raw frames, markers), which only the run itself reads."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name not in exclude and ".poseforge" not in p.parts and p.name != "catalog.json"
            and not p.name.startswith(".")}


def _size_kib(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) // 1024


def _one_line_disk_full(capsys, command: str, disk: Path) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    line = err[0]
    assert line.startswith(f"poseforge {command}: error: {disk}/") and "the disk is full" in line, line
    assert "re-run" in line and "Traceback" not in line
    return line


def test_render_on_a_full_disk_says_so_and_resumes(tmp_path, small_disk, capsys):
    catalog = make_catalog(tmp_path / "catalog", names=("lpart", "crate")).root
    renderer = ["--blender", stand_in_renderer(tmp_path)]
    ref = tmp_path / "ref"
    assert main(["render", "benchmark", "--catalog", str(catalog), "--out", str(ref), *renderer, *RENDER_ARGS]) == 0
    expected, total = _files(ref), _size_kib(ref)
    capsys.readouterr()
    lines = []
    for fraction in FILL_FRACTIONS:
        disk = small_disk(int(total * fraction))
        out = disk / "ds"
        assert main(["render", "benchmark", "--catalog", str(catalog), "--out", str(out), *renderer, *RENDER_ARGS]) == 2
        lines.append(_one_line_disk_full(capsys, "render", disk))
        moved = tmp_path / f"freed{fraction}"  # space freed: the same output, on a disk with room
        shutil.copytree(out, moved, symlinks=True)
        assert main(["render", "benchmark", "--catalog", str(catalog), "--out", str(moved), *renderer, *RENDER_ARGS]) == 0
        assert _files(moved) == expected, fraction
    assert len({line.split(": cannot write")[0] for line in lines}) >= 2, lines  # filled at different files


def test_ingest_on_a_full_disk_says_so_and_resumes(tmp_path, small_disk, capsys):
    samples = tmp_path / "samples"
    write_samples(samples)
    ref = tmp_path / "ref"
    assert main(["ingest", str(samples), "--catalog", str(ref), "--workers", "1"]) == 0
    expected, total = _files(ref), _size_kib(ref)
    capsys.readouterr()
    for fraction in (0.1, 0.5):
        disk = small_disk(int(total * fraction))
        cat = disk / "cat"
        assert main(["ingest", str(samples), "--catalog", str(cat), "--workers", "1"]) == 2
        out = capsys.readouterr()
        errors = [ln for ln in out.err.splitlines() if "error" in ln]
        assert len(errors) == 1 and errors[0].startswith(f"poseforge ingest: error: {disk}/"), out.err
        assert "the disk is full" in errors[0] and "failed  " not in out.out  # no mesh blamed for the disk
        moved = tmp_path / f"freed{fraction}"
        shutil.copytree(cat, moved)
        assert main(["ingest", str(samples), "--catalog", str(moved), "--workers", "1"]) == 0
        assert _files(moved) == expected, fraction
