"""Load a catalog model into the bpy scene, in its canonical frame, as one object.

:func:`load_catalog_model` imports ``models/<id>/model.glb`` (canonical frame, metres,
glTF axes) with Blender's glTF importer, which bakes glTF → Blender axes into the
vertices (Blender (x, y, z) = (x, -z, y) of glTF, as ``pipeline.core.frames.GLTF_TO_BLENDER``),
joins the parts into one object with all materials as slots, and leaves the object
transform at identity: canonical forward +x, up +z in Blender. ``model.ply`` (mm) holds
the same vertices.

Batch job ``load-model`` (checks and dumps, used by tests and for debugging)::

    python blender_addon/batch.py load-model CATALOG ID [--dump OUT.json] [--vertices OUT.npy]

Only bpy and the standard library here (this module also runs inside the UI extension).
"""
import argparse
import json
import os

import bpy

PROP_RECORD = "poseforge_record_id"
PROP_OBJ_ID = "poseforge_obj_id"
PROP_SYMMETRY = "poseforge_symmetry"


PROP_STAMP = "poseforge_model_stamp"


def _file_stamp(path: str) -> str:
    """Identifies one version of a model file (path, size, mtime)."""
    st = os.stat(path)
    return f"{os.path.abspath(path)}|{st.st_size}|{st.st_mtime_ns}"


class CatalogImportError(RuntimeError):
    """A catalog record or its model file is missing or unreadable."""


def read_record(catalog_root: str, record_id: str) -> dict:
    """The record ``record_id`` of ``catalog_root/catalog.json`` as a dict."""
    path = os.path.join(catalog_root, "catalog.json")
    try:
        with open(path, encoding="utf-8") as f:
            records = json.load(f).get("records", {})
    except (OSError, ValueError) as e:
        raise CatalogImportError(f"{path}: cannot read catalog ({e})") from None
    if record_id not in records:
        raise CatalogImportError(f"{path}: no record {record_id!r}")
    return records[record_id]


def load_catalog_model(catalog_root: str, record_id: str, name: "str | None" = None, collection=None,
                       matrix_world=None, reuse_mesh: bool = True):
    """Add the catalog model ``record_id`` to the scene; returns the ``bpy.types.Object``.

    name: object name (default the record id). collection: where to link it (default the
    scene collection). matrix_world: ``(4, 4)`` Blender-axes transform (nested lists or a
    ``mathutils.Matrix``; convert y-up poses with ``pipeline.core.frames.gltf_to_blender_transform``);
    default identity, i.e. the canonical frame. reuse_mesh: share the mesh datablock of an
    earlier import of the same record (fast repeated scene builds); a model file
    rewritten since (``annotate_record``) is imported again.

    The object carries custom properties ``poseforge_record_id``, ``poseforge_obj_id`` and
    ``poseforge_symmetry``.
    """
    record = read_record(catalog_root, record_id)
    glb = os.path.join(catalog_root, record.get("files", {}).get("glb", os.path.join("models", record_id, "model.glb")))
    if not os.path.isfile(glb):
        raise CatalogImportError(f"{glb}: model file missing")
    mesh_name = f"poseforge:{record_id}"
    stamp = _file_stamp(glb)
    mesh = bpy.data.meshes.get(mesh_name) if reuse_mesh else None
    if mesh is not None and mesh.get(PROP_STAMP) != stamp:
        mesh.name = mesh_name + ".stale"  # the model was edited (annotate): import it again
        mesh = None
    if mesh is None:
        mesh = import_joined_mesh(glb)
        mesh.name = mesh_name
        mesh[PROP_STAMP] = stamp
    obj = bpy.data.objects.new(name or record_id, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    if matrix_world is not None:
        import mathutils

        obj.matrix_world = mathutils.Matrix([list(row) for row in matrix_world])
    obj[PROP_RECORD] = record_id
    obj[PROP_OBJ_ID] = int(record.get("obj_id", 0))
    obj[PROP_SYMMETRY] = str(record.get("symmetry", "none"))
    return obj


def import_joined_mesh(glb: str):
    """Import a GLB and return one mesh datablock with every part (world transforms
    applied) and every material; the temporary objects are removed."""
    before = set(bpy.data.objects)
    result = bpy.ops.import_scene.gltf(filepath=glb, loglevel=50)
    if "FINISHED" not in result:
        raise CatalogImportError(f"{glb}: Blender's glTF importer returned {sorted(result)}")
    new = [o for o in bpy.data.objects if o not in before]
    meshes = [o for o in new if o.type == "MESH"]
    if not meshes:
        for o in new:
            bpy.data.objects.remove(o, do_unlink=True)
        raise CatalogImportError(f"{glb}: no mesh in the model file")
    # bake each part's world transform (the catalog writes identity nodes; be safe anyway)
    for o in meshes:
        if any(abs(o.matrix_world[i][j] - (1.0 if i == j else 0.0)) > 1e-12 for i in range(4) for j in range(4)):
            o.data = o.data.copy()
            o.data.transform(o.matrix_world)
            o.matrix_world.identity()
    keep = meshes[0]
    others = [o.name for o in new if o != keep]  # names: join removes the joined objects
    if len(meshes) > 1:
        with bpy.context.temp_override(active_object=keep, object=keep, selected_objects=meshes,
                                       selected_editable_objects=meshes):
            bpy.ops.object.join()
    mesh = keep.data
    for name in others:
        if name in bpy.data.objects:
            bpy.data.objects.remove(bpy.data.objects[name], do_unlink=True)
    bpy.data.objects.remove(keep, do_unlink=True)
    return mesh


def object_vertices(obj) -> list:
    """World-space vertex coordinates of ``obj`` (Blender axes, metres), ``[(x, y, z)...]``."""
    M = obj.matrix_world
    return [tuple(M @ v.co) for v in obj.data.vertices]


def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="batch.py load-model", description="Load a catalog model in Blender and report it.")
    parser.add_argument("catalog")
    parser.add_argument("record_id")
    parser.add_argument("--dump", help="write a JSON summary (vertex/face counts, materials, bounds) here")
    parser.add_argument("--vertices", help="write the world vertices (n, 3) float64, Blender axes, as .npy")
    args = parser.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = load_catalog_model(args.catalog, args.record_id)
    verts = object_vertices(obj)
    xs, ys, zs = zip(*verts)
    summary = {
        "name": obj.name, "record_id": obj[PROP_RECORD], "obj_id": obj[PROP_OBJ_ID],
        "vertices": len(obj.data.vertices), "faces": len(obj.data.polygons),
        "materials": [m.name for m in obj.data.materials if m is not None],
        "images": sorted(i.name for i in bpy.data.images if i.size[0] > 0),
        "objects_in_scene": len(bpy.context.scene.objects),
        "bounds_min": [min(xs), min(ys), min(zs)], "bounds_max": [max(xs), max(ys), max(zs)],
    }
    if args.vertices:
        import numpy as np

        np.save(args.vertices, np.asarray(verts, dtype=np.float64))
    if args.dump:
        with open(args.dump, "w", encoding="utf-8") as f:
            json.dump(summary, f)
    print(json.dumps(summary))
    return 0

