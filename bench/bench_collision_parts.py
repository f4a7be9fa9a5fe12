"""Collision parts of real-world geometry for the DR physics drop: parts, time and memory.

    .venv/bin/python bench/bench_collision_parts.py [--components 600] [--texture 2048]

Per mesh of the generated messy corpus (``tests/messy_geometry.py``) and of
pybullet_data's held-out meshes (test extra): vertices as stored and welded, connected
pieces before welding (``Trimesh.split``, what the old planner split visuals by) and
after, collision parts, seconds and the tracemalloc peak of
:func:`pipeline.planning.physics.collision_parts` (CoACD runs on the concave pieces).

Then the memory case: ``--components`` unwelded textured cubes on one ``--texture``²
image, collision parts and the settle check of two of them, in a child process: peak
RSS growth (the old split copied the texture once per piece: 6 pieces per cube).

Figures go to stdout and ``bench/out/collision_parts.json``.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import messy_geometry as mg
import trimesh
from heldout_meshes import pybullet_data_path

from pipeline.planning.physics import collision_geometry, collision_parts

PYBULLET = ("cube.obj", "duck.obj", "teddy2_VHACD_CHs.obj", "bunny.obj", "objects/mug.obj", "torus/torus_textured.obj",
            "soccerball.obj", "lego/lego.obj", "samurai_monastry.obj")

CHILD = """
import json, resource, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import messy_geometry as mg
from pipeline.planning import physics
mesh = mg.many_components_textured(int(sys.argv[2]), texture_px=int(sys.argv[3]))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
import time
t = time.perf_counter()
parts = physics.collision_parts(mesh)
t_parts = time.perf_counter() - t
T2 = np.eye(4)
T2[0, 3] = 0.05
physics.check_settled([mesh, mesh], [np.eye(4), T2])
print(json.dumps({"parts": len(parts), "parts_s": t_parts, "total_s": time.perf_counter() - t,
                  "rss_growth_mb": (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024}))
"""


def measure(name: str, mesh: trimesh.Trimesh) -> dict:
    unwelded = len(mesh.split(only_watertight=False)) if len(mesh.faces) <= 50000 else None
    tracemalloc.start()
    t = time.perf_counter()
    parts = collision_parts(mesh)
    seconds = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    g = collision_geometry(mesh)
    return {"mesh": name, "vertices": len(mesh.vertices), "welded_vertices": len(g.mesh.vertices),
            "pieces_unwelded": unwelded, "pieces_welded": g.n_components, "parts": len(parts),
            "seconds": round(seconds, 3), "peak_mb": round(peak / 1e6, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--components", type=int, default=600)
    ap.add_argument("--texture", type=int, default=2048)
    args = ap.parse_args()
    rows = [measure(name, build()) for name, (build, _) in mg.CORPUS.items()]
    root = pybullet_data_path()
    if root is not None:
        rows += [measure(f"pybullet:{f}", trimesh.load_mesh(root / f, process=False)) for f in PYBULLET]
    print(f"{'mesh':36s} {'V':>7s} {'welded':>7s} {'pieces':>7s} {'welded':>7s} {'parts':>5s} {'s':>7s} {'MB':>6s}")
    for r in rows:
        print(f"{r['mesh']:36s} {r['vertices']:7d} {r['welded_vertices']:7d} {str(r['pieces_unwelded']):>7s} "
              f"{r['pieces_welded']:7d} {r['parts']:5d} {r['seconds']:7.2f} {r['peak_mb']:6.1f}")
    tests = Path(__file__).resolve().parents[1] / "tests"
    proc = subprocess.run([sys.executable, "-c", CHILD, str(tests), str(args.components), str(args.texture)],
                          capture_output=True, text=True, cwd=tests.parent, check=True)
    memory = {"components": args.components, "texture_px": args.texture, **json.loads(proc.stdout.splitlines()[-1])}
    print(f"\n{args.components} unwelded textured cubes ({6 * args.components} pieces unwelded), "
          f"{args.texture}² texture: {memory['parts']} parts in {memory['parts_s']:.2f} s; with the settle check "
          f"{memory['total_s']:.2f} s, peak RSS growth {memory['rss_growth_mb']:.0f} MB")
    out = Path(__file__).resolve().parent / "out"
    out.mkdir(exist_ok=True)
    (out / "collision_parts.json").write_text(json.dumps({"meshes": rows, "memory": memory,
                                                          "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024},
                                                         indent=1))


if __name__ == "__main__":
    main()
