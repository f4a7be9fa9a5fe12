"""Ingest throughput: models per second on the built-in samples and on large meshes.

    .venv/bin/python bench/bench_ingest.py [--large 4] [--faces 250000] [--workers 1 2]

Prints, per set and worker count, models per second (wall clock, including process
start-up) and the mean time per model of each stage (load, canonicalize, symmetry,
export; summed over workers, so it is CPU time per model). Large meshes are generated
here: a dense, anisotropic mug-like solid (sphere body + torus handle) with UVs and a
texture, ``--faces`` faces or more each, written as GLB. Figures go to stdout and
``bench/out/ingest.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.assets.ingest import collect_sources, ingest
from pipeline.assets.samples import write_samples

STAGES = ("load", "canonicalize", "symmetry", "export")


def large_mesh(min_faces: int, variant: int) -> trimesh.Trimesh:
    """A textured mug-like solid with at least ``min_faces`` faces (metres, y up)."""
    handle_faces = 128 * 32 * 2
    subdiv = int(np.ceil(np.log(max(min_faces - handle_faces, 20) / 20) / np.log(4)))
    body = trimesh.creation.icosphere(subdivisions=max(subdiv, 1), radius=0.04)
    body.apply_scale((1.0, 1.3 + 0.1 * variant, 1.0))
    handle = trimesh.creation.torus(major_radius=0.025, minor_radius=0.006, major_sections=128, minor_sections=32)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    handle.apply_translation((0.05, 0.0, 0.0))
    mesh = trimesh.util.concatenate([body, handle])
    v = mesh.vertices
    uv = np.column_stack([(np.arctan2(v[:, 2], v[:, 0]) + np.pi) / (2 * np.pi), (v[:, 1] - v[:, 1].min()) / np.ptp(v[:, 1])])
    rng = np.random.default_rng(variant)
    img = Image.fromarray((rng.random((64, 64, 3)) * 255).astype(np.uint8))
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=img)
    return mesh


def run_set(name: str, src: Path, workers: int, work: Path) -> dict:
    items, _ = collect_sources([src])
    cat = work / f"cat-{name}-{workers}"
    shutil.rmtree(cat, ignore_errors=True)
    t0 = time.perf_counter()
    report = ingest(items, cat, workers=workers)
    wall = time.perf_counter() - t0
    n = len(report.added)
    per_model = {k: report.timings.get(k, 0.0) / max(n, 1) for k in STAGES}
    return {"set": name, "workers": workers, "models": n, "failures": len(report.failures), "wall_s": wall,
            "models_per_s": n / wall if wall > 0 else float("nan"), "stage_s_per_model": per_model}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--large", type=int, default=4, help="number of large meshes (default 4)")
    parser.add_argument("--faces", type=int, default=250_000, help="faces per large mesh, at least (default 250000)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "out" / "ingest.json"))
    args = parser.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="poseforge-bench-ingest-"))
    try:
        samples = work / "samples"
        write_samples(samples)
        large = work / "large"
        large.mkdir()
        faces = []
        for i in range(args.large):
            mesh = large_mesh(args.faces, i)
            faces.append(len(mesh.faces))
            mesh.export(large / f"large_{i}.glb")
        print(f"# {os.cpu_count()} cores; samples: {len(list(samples.glob('*.glb')))} models; "
              f"large: {args.large} models of {min(faces) if faces else 0}-{max(faces) if faces else 0} faces")
        rows = []
        for name, src in (("samples", samples), ("large", large)):
            for w in args.workers:
                row = run_set(name, src, w, work)
                rows.append(row)
                st = row["stage_s_per_model"]
                print(f"{name:8s} workers={w}  {row['models']:3d} models  {row['wall_s']:7.2f} s  "
                      f"{row['models_per_s']:6.2f} models/s  per model: "
                      + "  ".join(f"{k} {st[k]:.3f} s" for k in STAGES)
                      + (f"  ({row['failures']} failed)" if row["failures"] else ""))
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"cores": os.cpu_count(), "large_faces": faces, "rows": rows}, indent=2))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
