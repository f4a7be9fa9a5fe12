"""Blender side: a catalog model loaded into bpy equals its model.ply (mm → m, glTF → Blender axes)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from asset_fixtures import REPO, glb_bytes, l_shape, similarity, textured, two_part_scene
from scipy.spatial import cKDTree

from pipeline.assets.catalog import Catalog
from pipeline.assets.export import read_ply_mm
from pipeline.assets.ingest import SourceItem, ingest
from pipeline.core.frames import bop_model_points_to_canonical, gltf_to_blender_points

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("blender_import")
    scene, _ = two_part_scene()
    (tmp / "two_part.glb").write_bytes(glb_bytes(scene))
    drill = textured(l_shape())
    drill.apply_transform(similarity(((1, 1, 0), 1.1), 1.0, (0.05, 0.1, -0.2)))
    (tmp / "drill.glb").write_bytes(glb_bytes(drill))
    ingest([SourceItem(str(tmp / "two_part.glb"), record_id="two_part"), SourceItem(str(tmp / "drill.glb"), record_id="drill")],
           tmp / "cat", workers=1)
    return tmp / "cat"


def _load_in_blender(cat_dir, rid, out_dir):
    npy, dump = out_dir / f"{rid}.npy", out_dir / f"{rid}.json"
    proc = subprocess.run([sys.executable, str(REPO / "blender_addon" / "batch.py"), "load-model", str(cat_dir), rid,
                           "--vertices", str(npy), "--dump", str(dump)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return np.load(npy), json.loads(dump.read_text())


@pytest.mark.parametrize("rid", ["two_part", "drill"])
def test_blender_vertices_equal_model_ply(catalog, rid, tmp_path):
    verts_bl, summary = _load_in_blender(catalog, rid, tmp_path)
    rec = Catalog.load(catalog).get(rid)
    ply_mm, faces = read_ply_mm(catalog / rec.files["ply"])
    expected = gltf_to_blender_points(bop_model_points_to_canonical(ply_mm))
    # one object; Blender holds the same vertex set (its importer may merge or split duplicates)
    assert summary["objects_in_scene"] == 1 and summary["name"] == rid
    assert summary["record_id"] == rid and summary["obj_id"] == rec.obj_id
    d_bl_to_ply = cKDTree(expected).query(verts_bl)[0]
    d_ply_to_bl = cKDTree(verts_bl).query(expected)[0]
    assert d_bl_to_ply.max() < 1e-5 and d_ply_to_bl.max() < 1e-5
    assert summary["faces"] == len(faces)
    # canonical frame in Blender: +z is up: the model's up extent is size[1]
    ext = np.array(summary["bounds_max"]) - np.array(summary["bounds_min"])
    assert np.allclose(ext, [rec.size[0], rec.size[2], rec.size[1]], atol=1e-5)
    if rid == "two_part":
        assert len(summary["materials"]) == 2 and len(summary["images"]) == 1


RELOAD_SCRIPT = """
import sys, json
sys.path.insert(0, sys.argv[1])
import bpy
from blender_addon.catalog_import import load_catalog_model, object_vertices
from pipeline.assets.edits import annotate_record
bpy.ops.wm.read_factory_settings(use_empty=True)
cat, rid = sys.argv[2], sys.argv[3]
a = load_catalog_model(cat, rid)
b = load_catalog_model(cat, rid, name="again")            # shares the mesh datablock
annotate_record(cat, rid, rotate=["x:90"])                 # rewrites model.glb
c = load_catalog_model(cat, rid, name="edited")           # must see the edit
ext = lambda o: [max(v[i] for v in object_vertices(o)) - min(v[i] for v in object_vertices(o)) for i in range(3)]
print(json.dumps({"shared": a.data == b.data, "fresh": c.data != a.data, "before": ext(a), "after": ext(c)}))
"""


def test_reload_after_annotate_sees_the_edit(catalog, tmp_path):
    script = tmp_path / "reload.py"
    script.write_text(RELOAD_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(REPO), str(catalog), "drill"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["shared"] and out["fresh"]
    # rotate x:90 in glTF axes (y → z) is a swap of Blender's y and z extents
    assert np.allclose(out["after"], [out["before"][0], out["before"][2], out["before"][1]], atol=1e-5)
