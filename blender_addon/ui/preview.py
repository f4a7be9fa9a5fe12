"""Render a model with its review overlay into a PNG, headless (review sheets, README).

The overlay geometry (:func:`pipeline.review.overlay.overlay_geometry`) becomes real scene
geometry here — bevelled curves per layer in the layer's colour, text objects for the
labels — because ``gpu`` drawing is unavailable in background mode. Workbench renders it
in a fraction of a second::

    python -m blender_addon.ui.preview CATALOG RECORD_ID OUT.png [--ring] [--size 640x480]
"""
from __future__ import annotations

import argparse
import sys

import bpy
import numpy as np
from mathutils import Matrix

from pipeline.assets.catalog import Catalog
from pipeline.core.frames import look_at_opencv, opencv_camera_to_blender_matrix_world
from pipeline.review.overlay import OverlayGeometry, overlay_geometry
from pipeline.review.ring import ring_preview

#: Preview camera: azimuth (from +x towards +z) and elevation of the view direction, degrees.
VIEW_AZIMUTH_DEG, VIEW_ELEVATION_DEG = 35.0, 25.0
HORIZONTAL_FOV_DEG = 40.0


def preview_camera(extents: np.ndarray, width: int, height: int, ring: bool = False,
                   ring_radius: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``K (3, 3)`` and ``T_world_cam (4, 4)`` (canonical = world frame, OpenCV axes) of a
    3/4 view that frames the box of ``extents (3,)`` m (or the camera ring, radius m)."""
    fx = width / 2.0 / np.tan(np.radians(HORIZONTAL_FOV_DEG) / 2.0)
    K = np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fx, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    # the axes reach ~1x the longest side from the origin, their labels a bit further
    radius = max(float(np.linalg.norm(extents)) / 2.0, float(np.max(extents))) * 1.3
    radius = max(radius, ring_radius * 1.1 if ring else 0.0)
    tan_half = min(width, height) / 2.0 / fx
    distance = radius / np.sin(np.arctan(tan_half))
    az, el = np.radians(VIEW_AZIMUTH_DEG), np.radians(VIEW_ELEVATION_DEG)
    eye = distance * np.array([np.cos(el) * np.cos(az), np.sin(el), np.cos(el) * np.sin(az)])
    return K, look_at_opencv(eye, np.zeros(3))


def _material(name: str, rgba) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = tuple(rgba[:3]) + (1.0,)
    return mat


def _curve_object(name: str, segments: np.ndarray, radius: float, mat) -> bpy.types.Object:
    curve = bpy.data.curves.new(name, "CURVE")
    curve.dimensions = "3D"
    curve.bevel_depth = radius
    curve.bevel_resolution = 2
    for a, b in np.asarray(segments, dtype=np.float64):
        spline = curve.splines.new("POLY")
        spline.points.add(1)
        spline.points[0].co = (*a, 1.0)
        spline.points[1].co = (*b, 1.0)
    curve.materials.append(mat)
    obj = bpy.data.objects.new(name, curve)
    bpy.context.scene.collection.objects.link(obj)
    return obj


#: line half-widths in pixels (at the model's distance)
LINE_RADIUS_PX = {"axis_x": 2.0, "axis_y": 2.0, "axis_z": 2.0, "bbox": 0.8, "symmetry": 1.2, "ring": 0.8}


def build_overlay_objects(geometry: OverlayGeometry, scale: float, camera_obj, metres_per_px: float,
                          layers=None) -> list:
    """Scene objects for ``geometry``: bevelled lines :data:`LINE_RADIUS_PX` thick
    (``metres_per_px`` at the model), labels ``scale``-relative in size, facing the camera."""
    objects = []
    mats = {layer: _material(f"overlay:{layer}", rgba) for layer, rgba in geometry.colors.items()}
    for layer, segments in geometry.segments.items():
        if layers is None or layer in layers:
            radius = LINE_RADIUS_PX.get(layer, 0.8) * metres_per_px
            objects.append(_curve_object(f"overlay:{layer}", segments, radius, mats[layer]))
    for k, (layer, position, text) in enumerate(geometry.labels):
        if layers is not None and layer not in layers:
            continue
        font = bpy.data.curves.new(f"label:{k}", "FONT")
        font.body = text
        font.size = 0.07 * scale
        font.materials.append(mats[layer])
        obj = bpy.data.objects.new(f"label:{k}", font)
        obj.location = tuple(float(v) for v in position)
        bpy.context.scene.collection.objects.link(obj)
        track = obj.constraints.new("COPY_ROTATION")  # billboard: face the camera
        track.target = camera_obj
        objects.append(obj)
    return objects


def render_preview(catalog_root: str, record_id: str, out_png: str, width: int = 640, height: int = 480,
                   ring: bool = False) -> dict:
    """Render record ``record_id`` with its overlay to ``out_png``; returns ``{"K",
    "T_world_cam", "geometry"}`` (canonical frame = world) so callers can check pixels."""
    from ..catalog_import import load_catalog_model

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    record = Catalog.load(catalog_root).get(record_id)
    load_catalog_model(catalog_root, record_id, collection=scene.collection, reuse_mesh=False)
    plan = ring_preview(record.size, record.diameter, record.obj_id) if ring else None
    geometry = overlay_geometry(record.size, record.symmetry,
                                       plan["T_object_cam"] if ring else None, plan["positions"] if ring else None)
    K, T_world_cam = preview_camera(np.asarray(record.size), width, height, ring, plan["distance_m"] if ring else 0.0)
    cam_data = bpy.data.cameras.new("preview")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.lens = K[0, 0] * cam_data.sensor_width / width
    cam = bpy.data.objects.new("preview", cam_data)
    scene.collection.objects.link(cam)
    cam.matrix_world = Matrix(opencv_camera_to_blender_matrix_world(T_world_cam).tolist())
    scene.camera = cam
    metres_per_px = float(np.linalg.norm(T_world_cam[:3, 3])) / K[0, 0]
    build_overlay_objects(geometry, float(max(record.size)), cam, metres_per_px)
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "TEXTURE"
    scene.display.shading.background_type = "WORLD"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(out_png)
    world = bpy.data.worlds.new("preview")
    world.color = (0.02, 0.02, 0.025)
    scene.world = world
    bpy.ops.render.render(write_still=True)
    return {"K": K, "T_world_cam": T_world_cam, "geometry": geometry}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m blender_addon.ui.preview",
                                     description="Render a catalog model with its review overlay to a PNG.")
    parser.add_argument("catalog")
    parser.add_argument("record_id")
    parser.add_argument("out_png")
    parser.add_argument("--ring", action="store_true", help="include the ObjaversePose camera ring")
    parser.add_argument("--size", default="640x480", help="WxH pixels (default 640x480)")
    args = parser.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    render_preview(args.catalog, args.record_id, args.out_png, w, h, ring=args.ring)
    print(args.out_png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
