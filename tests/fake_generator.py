"""A stand-in for an image-to-3D generator (Hi3DGen / Trellis) in tests: called as
``python tests/fake_generator.py ANCHOR_JSON OUT_DIR`` like any ``--generator-cmd``.

It cannot see 3D from one image, so it cheats: it reads the dataset's model of the
anchor's object (found from the anchor's depth path), and writes it in an arbitrary
frame of its own — rotated, scaled by 0.37 and shifted — as ``OUT_DIR/mesh.ply``. What
poseforge must then do is exactly what a real generator's output needs: normalize it
into the unit sphere and recover pose and metric scale from the anchor. ``--fail
OBJ_ID`` exits 1 for that object (a generator that breaks on one item)."""
import json
import sys
from pathlib import Path

import numpy as np
import trimesh


def main(argv):
    fail = None
    if "--fail" in argv:
        i = argv.index("--fail")
        fail = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    request, out_dir = json.loads(Path(argv[0]).read_text()), Path(argv[1])
    if request["obj_id"] == fail:
        print("generator: out of memory", file=sys.stderr)
        return 1
    root = Path(request["depth_path"]).parents[3]  # <root>/<split>/<scene>/depth/<im>.png
    mesh = trimesh.load(root / "models" / f"obj_{request['obj_id']:06d}.ply", force="mesh", process=False)
    angle, axis = 1.1, np.array([0.3, -0.8, 0.5])
    T = trimesh.transformations.rotation_matrix(angle, axis / np.linalg.norm(axis))
    T[:3, :3] *= 0.37
    T[:3, 3] = [12.0, -3.0, 40.0]
    mesh.apply_transform(T)
    out_dir.mkdir(parents=True, exist_ok=True)
    mesh.export(out_dir / "mesh.ply")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
