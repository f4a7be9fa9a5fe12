"""Bad-but-real geometry (tests/messy_geometry.py) through `poseforge ingest` →
`render dr` (physics placement) → `validate`, in one small run (1 scene x 1 view per
target, 64x48, 1 spp, ideal depth).

Targets: a BoxTextured-like unwelded textured cube, a Duck-like mesh split at UV seams,
a fuze-like bottle with a 3-vertex UV chart, a zero-thickness sheet and a triangle soup;
the catalog's other models (non-manifold fins and bow tie, an open STL bowl, a box with
point and needle parts, hundreds of unwelded textured cubes, a concave U) are the
distractors. A 2 km box and a 5 µm sphere ingested at their true scale cannot be shown
by any DR view, and a one-triangle file cannot be ingested: each is one line naming its
file, and everything else goes on. No output holds a traceback; the dataset validates;
the settled scenes are checked with exact mesh intersections (manifold3d), independent
of the planner's own settle check."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import messy_geometry as mg
import numpy as np
import pytest
import trimesh
import yaml

from pipeline.bop.validate import validate_dataset
from pipeline.geometry.spec_geometry import object_mesh
from pipeline.planning.dr import load_dr_template
from pipeline.scene.scene_spec import SceneSpec

TARGETS = ("box_textured", "duck_like", "fuze_like", "zero_thickness_plane", "triangle_soup")
DISTRACTORS = ("non_manifold", "open_bowl", "point_parts", "many_components_textured", "concave_u")
TRUE_SCALE = ("huge_km", "tiny_um")  # ingested with --scale 1: km and µm in the catalog
REPO = Path(__file__).resolve().parents[1]


def _cli(*argv) -> tuple:
    """``poseforge ARGV`` as a user runs it: ``(exit code, stdout + stderr)``."""
    proc = subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, argv)], capture_output=True, text=True,
                          cwd=REPO, timeout=1200)
    return proc.returncode, proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("messy")
    mg.write_corpus(root / "src", TARGETS + DISTRACTORS)
    mg.write_corpus(root / "src_true_scale", TRUE_SCALE)
    trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.08, 0.01]], [[0, 1, 2]], process=False).export(
        root / "src" / "single_triangle.ply")
    cat, out = root / "catalog", root / "ds"
    results = [_cli("ingest", "--catalog", cat, "--workers", "1", "--scale", "1", root / "src_true_scale"),
               _cli("ingest", "--catalog", cat, "--workers", "1", root / "src")]
    tpl = load_dr_template()
    tpl["distractors"].update(catalog_share=1.0, catalog_pool=12)  # every catalog model may be a distractor
    (root / "dr.yaml").write_text(yaml.safe_dump(tpl))
    records = json.loads((cat / "catalog.json").read_text())["records"]
    by_name = {Path(r["source_path"]).stem: k for k, r in records.items()}
    results.append(_cli("render", "dr", "--catalog", cat, "--out", out, "--template", root / "dr.yaml",
                        "--objects", ",".join(by_name[n] for n in TARGETS + TRUE_SCALE), "--scenes", "1",
                        "--views", "1", "--resolution", "64x48", "--samples", "1", "--denoiser", "none",
                        "--depth", "ideal", "--pool", "1", "--variants", "1", "--distractors", "4",
                        "--placement", "physics", "--workers", "1"))
    results.append(_cli("validate", out))
    return {"root": root, "catalog": cat, "out": out, "results": results, "by_name": by_name}


@pytest.mark.blender
def test_no_traceback_and_every_command_succeeds(run):
    for code, text in run["results"]:
        assert "Traceback" not in text and "Error:" not in text, text[-3000:]
        assert code == 0, text[-3000:]


@pytest.mark.blender
def test_one_line_per_unusable_model_and_the_job_goes_on(run):
    assert set(run["by_name"]) == set(TARGETS + DISTRACTORS + TRUE_SCALE)  # all but the one triangle
    (failure,) = json.loads((run["catalog"] / "failures.json").read_text())
    assert failure["file"].endswith("single_triangle.ply") and "\n" not in failure["reason"]
    ingest_lines = [line for line in run["results"][1][1].splitlines() if "single_triangle.ply" in line]
    assert len(ingest_lines) == 1 and ingest_lines[0].startswith("failed")
    report = json.loads((run["out"] / "report.json").read_text())
    planning = {f["catalog_id"]: f["reason"] for f in report["planning_failures"]}
    assert set(planning) == {run["by_name"][n] for n in TRUE_SCALE}, planning
    for cid, reason in planning.items():
        assert "\n" not in reason and f"{cid}/model.glb" in reason and " m across" in reason
    assert report["images_written"] == report["images_planned"] == len(TARGETS)
    assert not report["render_failures"] and not report["failed_frames"]


@pytest.mark.blender
def test_dataset_validates(run):
    rep = validate_dataset(run["out"])
    assert rep.ok, rep.summary()
    assert rep.stats["images"] == len(TARGETS)


def _manifold(mesh: trimesh.Trimesh, T: np.ndarray):
    """An exact solid of a welded watertight mesh at pose ``T``, or ``None``."""
    import manifold3d

    m = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)  # welded, geometry only
    if not m.is_watertight or not m.is_volume:
        return None
    m.apply_transform(T)
    solid = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.asarray(m.vertices, dtype=np.float32),
                                                tri_verts=np.asarray(m.faces, dtype=np.uint32)))
    return solid if solid.status() == manifold3d.Error.NoError and solid.volume() > 0 else None


@pytest.mark.blender
def test_settled_scenes_rest_without_interpenetrating(run):
    dataset = json.loads((run["out"] / "dataset.json").read_text())
    placement = dataset["placement"]
    assert placement["mode"] == "physics" and placement["scenes_checked"] == len(TARGETS)
    specs = [SceneSpec.from_dict(json.loads(p.read_text()))
             for p in sorted((run["out"] / ".poseforge" / "raw").glob("*/*/*/spec.json"))]
    settled = [s for s in specs if s.frame["tags"]["placement"] == "physics"]
    assert len(settled) >= placement["scenes_ok"] >= len(TARGETS) - 1, placement
    pairs = 0
    for spec in settled:
        walls = set(spec.frame["tags"]["wall_instance_ids"])
        objs = [o for o in spec.objects if o.instance_id not in walls]
        meshes = [object_mesh(o) for o in objs]
        Ts = [np.asarray(o.T_world_object) for o in objs]
        for m, T in zip(meshes, Ts, strict=True):  # nothing sunk into the floor
            assert trimesh.transform_points(m.vertices, T)[:, 1].min() > -0.0015
        solids = [_manifold(m, T) for m, T in zip(meshes, Ts, strict=True)]
        for i in range(len(objs)):
            for j in range(i + 1, len(objs)):
                if solids[i] is None or solids[j] is None:
                    continue
                pairs += 1
                overlap = (solids[i] ^ solids[j]).volume()
                assert overlap <= 0.02 * min(solids[i].volume(), solids[j].volume()), (spec.frame, i, j, overlap)
    assert pairs >= 10  # the check saw solids: welded cubes, the duck, the bottle, primitives


@pytest.mark.blender
def test_welded_parts_reach_the_simulation(run):
    """The collision parts the drop used (cached beside the physics results) are welded
    pieces: one part for the unwelded cube, the UV-split duck and the fuze-like bottle."""
    from pipeline.geometry.spec_geometry import load_canonical_mesh
    from pipeline.planning.physics import cached_collision_parts

    cache = run["out"] / ".poseforge" / "collision"
    before = sorted(p.name for p in cache.glob("*.json"))
    assert before
    for name, n_parts in (("box_textured", 1), ("duck_like", 1), ("fuze_like", 1), ("zero_thickness_plane", 1)):
        path = run["catalog"] / "models" / run["by_name"][name] / "model.glb"
        parts = cached_collision_parts(load_canonical_mesh(str(path)), cache)
        assert len(parts) == n_parts, name
    assert sorted(p.name for p in cache.glob("*.json")) == before  # read back: the run computed them
