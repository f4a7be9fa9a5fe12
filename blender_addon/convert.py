"""Batch job ``convert``: any mesh file Blender reads → one joined GLB (glTF axes).

Usage (through the batch entry script, which turns any exception into exit code 1)::

    python blender_addon/batch.py convert IN OUT.glb [--report REPORT.json]
    blender -b --factory-startup -P blender_addon/batch.py -- convert IN OUT.glb

Used by :func:`pipeline.assets.loading.convert_with_blender` for what trimesh cannot
read (FBX, USD, Alembic, .blend, Draco-compressed glTF). Armatures are put in their rest
pose and every modifier is applied, animations and shape-key animation are dropped, all
mesh objects are joined into one (materials kept as slots) and exported as GLB with y up.
The report lists what was dropped, as warnings for the catalog record, and where the up
axis comes from (the FBX GlobalSettings axes, a text USD layer's ``upAxis``, ...): the
importers apply the file's declared axes, so the GLB's +y is the file's declared up.
"""
import argparse
import json
import os

import bpy

IMPORTERS = {
    ".fbx": lambda p: bpy.ops.import_scene.fbx(filepath=p),
    ".glb": lambda p: bpy.ops.import_scene.gltf(filepath=p, loglevel=50),
    ".gltf": lambda p: bpy.ops.import_scene.gltf(filepath=p, loglevel=50),
    ".obj": lambda p: bpy.ops.wm.obj_import(filepath=p),
    ".ply": lambda p: bpy.ops.wm.ply_import(filepath=p),
    ".stl": lambda p: bpy.ops.wm.stl_import(filepath=p),
    ".usd": lambda p: bpy.ops.wm.usd_import(filepath=p),
    ".usda": lambda p: bpy.ops.wm.usd_import(filepath=p),
    ".usdc": lambda p: bpy.ops.wm.usd_import(filepath=p),
    ".usdz": lambda p: bpy.ops.wm.usd_import(filepath=p),
    ".abc": lambda p: bpy.ops.wm.alembic_import(filepath=p),
}


class ConvertError(RuntimeError):
    """The input has nothing to convert, or an importer failed."""


def import_any(path: str) -> None:
    """Import ``path`` into an empty scene (``.blend`` files are opened)."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".blend":
        bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
        return
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if ext not in IMPORTERS:
        raise ConvertError(f"no Blender importer for {ext or '(no extension)'}")
    result = IMPORTERS[ext](path)
    if "FINISHED" not in result:
        raise ConvertError(f"Blender's importer returned {sorted(result)}")


def bake_to_rest(warnings: list) -> list:
    """Rest pose, modifiers applied, parents cleared (world transform kept), animation
    dropped; non-mesh objects removed. Returns the mesh objects."""
    scene = bpy.context.scene
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]
    for arm in armatures:
        arm.data.pose_position = "REST"
    n_actions = len(bpy.data.actions)
    if armatures or n_actions:
        warnings.append(f"{len(armatures)} armature(s), {n_actions} animation(s) ignored: took the rest pose")
    for obj in scene.objects:
        obj.animation_data_clear()
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    meshes = [o for o in scene.objects if o.type == "MESH"]
    others = sorted({o.type for o in scene.objects if o.type not in ("MESH", "ARMATURE", "EMPTY", "CAMERA", "LIGHT")})
    if others:
        warnings.append(f"non-mesh objects ignored: {', '.join(others)}")
    if not meshes:
        raise ConvertError("no mesh objects in the file")
    for obj in meshes:
        world = obj.matrix_world.copy()
        baked = bpy.data.meshes.new_from_object(obj.evaluated_get(depsgraph), preserve_all_data_layers=True, depsgraph=depsgraph)
        obj.modifiers.clear()
        if obj.data.shape_keys is not None:
            obj.shape_key_clear()
        obj.data = baked
        obj.parent = None
        obj.matrix_world = world
    for obj in [o for o in scene.objects if o.type != "MESH"]:
        bpy.data.objects.remove(obj, do_unlink=True)
    return meshes


def join_meshes(meshes: list):
    """Join mesh objects into the first one (materials become slots)."""
    if len(meshes) == 1:
        return meshes[0]
    with bpy.context.temp_override(active_object=meshes[0], object=meshes[0], selected_objects=meshes,
                                   selected_editable_objects=meshes):
        bpy.ops.object.join()
    return meshes[0]


def export_glb(path: str) -> None:
    result = bpy.ops.export_scene.gltf(
        filepath=path, export_format="GLB", export_yup=True, export_apply=True,
        export_animations=False, export_skins=False, export_morph=False, use_selection=False,
        export_cameras=False, export_lights=False,
    )
    if "FINISHED" not in result or not os.path.isfile(path):
        raise ConvertError(f"glTF export failed: {sorted(result)}")


AXIS_NAMES = "XYZ"


def fbx_axes(path: str) -> str | None:
    """``"up +Y, front +Z"`` from an FBX file's GlobalSettings (what Blender's importer
    applies by default), or ``None`` where it cannot be read."""
    try:
        from io_scene_fbx import parse_fbx

        root, _ = parse_fbx.parse(path)
        settings = next(e for e in root.elems if e.id == b"GlobalSettings")
        props = next(e for e in settings.elems if e.id == b"Properties70")
        values = {p.props[0]: p.props[-1] for p in props.elems if p.props}
        up, up_sign = int(values.get(b"UpAxis", 1)), int(values.get(b"UpAxisSign", 1))
        front, front_sign = int(values.get(b"FrontAxis", 2)), int(values.get(b"FrontAxisSign", 1))
        return (f"up {'+' if up_sign > 0 else '-'}{AXIS_NAMES[up]}, "
                f"front {'+' if front_sign > 0 else '-'}{AXIS_NAMES[front]}")
    except Exception:  # an exotic or ASCII FBX: the importer still applied its axes
        return None


def usda_up_axis(path: str) -> str | None:
    """The ``upAxis`` of a text USD layer's metadata, or ``None`` (binary, or not set)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            head = f.read(20000)
    except OSError:
        return None
    if not head.startswith("#usda"):
        return None
    for line in head.splitlines():
        words = line.replace("=", " ").replace('"', " ").split()
        if len(words) >= 2 and words[0] == "upAxis":
            return words[1]
    return None


def declared_up(src: str) -> str:
    """Where the up axis of the converted GLB (always +y: the importers turn the file's
    axes into Blender's z-up, the export into glTF's y-up) comes from, for the record."""
    ext = os.path.splitext(src)[1].lower()
    if ext == ".fbx":
        axes = fbx_axes(src)
        return f"FBX GlobalSettings ({axes}), applied by Blender's importer" if axes else \
            "FBX GlobalSettings up axis, applied by Blender's importer"
    if ext in (".usd", ".usda", ".usdc", ".usdz"):
        axis = usda_up_axis(src)
        return f"USD stage upAxis {axis}, applied by Blender's importer" if axis else \
            "USD stage upAxis, applied by Blender's importer"
    if ext == ".blend":
        return ".blend scene (z up)"
    if ext == ".abc":
        return "Alembic (y up), applied by Blender's importer"
    if ext in (".glb", ".gltf"):
        return "glTF 2.0 spec (+y up)"
    return f"{ext} as Blender imports it"


def convert(src: str, out_glb: str) -> dict:
    """Convert ``src`` to ``out_glb``; returns ``{"warnings", "objects", "vertices", "faces",
    "declared_up"}`` (``declared_up``: where the GLB's +y up comes from, see
    :func:`declared_up`)."""
    if not os.path.isfile(src):
        raise ConvertError(f"{src}: file not found")
    warnings: list = []
    import_any(os.path.abspath(src))
    meshes = bake_to_rest(warnings)
    n_objects = len(meshes)
    joined = join_meshes(meshes)
    n_faces = len(joined.data.polygons)
    if n_faces == 0:
        raise ConvertError("the meshes have no faces")
    os.makedirs(os.path.dirname(os.path.abspath(out_glb)) or ".", exist_ok=True)
    tmp = out_glb + ".part.glb"
    export_glb(tmp)
    os.replace(tmp, out_glb)
    return {"warnings": warnings, "objects": n_objects, "vertices": len(joined.data.vertices), "faces": n_faces,
            "declared_up": declared_up(src)}


def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="batch.py convert", description="Convert a mesh file to one joined GLB.")
    parser.add_argument("src")
    parser.add_argument("out_glb")
    parser.add_argument("--report", help="write a JSON report (warnings, counts) here")
    args = parser.parse_args(argv)
    report = convert(args.src, args.out_glb)
    if args.report:
        with open(args.report, "w", encoding="utf-8") as f:
            json.dump(report, f)
    print(f"converted {args.src} -> {args.out_glb}: {report['objects']} object(s), {report['faces']} faces")
    return 0
