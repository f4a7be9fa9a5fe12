"""Viewport overlay of the review model: canonical axes, box with size, symmetry axes
with their order glyphs, camera ring. The geometry is :func:`pipeline.review.overlay.overlay_geometry`;
this module only hands it to ``gpu`` (lines, points) and ``blf`` (labels).

Draw handlers are added only in interactive sessions: ``gpu`` drawing is unavailable in
background mode.
"""
from __future__ import annotations

import bpy
import numpy as np

from . import state

#: layer → scene property that switches it on
LAYER_SWITCH = {"axis_x": "show_axes", "axis_y": "show_axes", "axis_z": "show_axes", "bbox": "show_bbox",
                "symmetry": "show_symmetry", "ring": "show_ring", "candidates": "show_candidates"}
LINE_WIDTH = {"axis_x": 4.0, "axis_y": 4.0, "axis_z": 4.0, "bbox": 1.5, "symmetry": 2.5, "ring": 1.5}
_HANDLES: list = []


def visible_layers(props) -> set:
    return {layer for layer, switch in LAYER_SWITCH.items() if getattr(props, switch)}


def draw_lines(context, gpu=None, batch_for_shader=None) -> int:
    """POST_VIEW callback: every visible segment layer as one polyline batch, candidates as
    points. Depth testing stays off, so axes and box show through the model. ``gpu`` / ``batch_for_shader`` are injectable for tests. Returns batches drawn."""
    if gpu is None:
        import gpu
        from gpu_extras.batch import batch_for_shader
    geometry = state.overlay_for(context.scene)
    if geometry is None:
        return 0
    layers = visible_layers(context.scene.poseforge)
    region = context.region
    viewport = (float(region.width), float(region.height)) if region is not None else (1.0, 1.0)
    shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    gpu.state.blend_set("ALPHA")
    drawn = 0
    for layer, segments in geometry.segments.items():
        if layer not in layers:
            continue
        batch = batch_for_shader(shader, "LINES", {"pos": np.asarray(segments, dtype=np.float32).reshape(-1, 3)})
        shader.uniform_float("viewportSize", viewport)
        shader.uniform_float("lineWidth", LINE_WIDTH.get(layer, 1.5))
        shader.uniform_float("color", geometry.colors[layer])
        batch.draw(shader)
        drawn += 1
    points = geometry.points.get("candidates")
    if points is not None and "candidates" in layers:
        point_shader = gpu.shader.from_builtin("POINT_UNIFORM_COLOR")
        batch = batch_for_shader(point_shader, "POINTS", {"pos": np.asarray(points, dtype=np.float32)})
        point_shader.uniform_float("color", geometry.colors["candidates"])
        point_shader.uniform_float("size", 5.0)
        batch.draw(point_shader)
        drawn += 1
    gpu.state.blend_set("NONE")
    return drawn


def draw_labels(context, blf=None, to_region=None) -> int:
    """POST_PIXEL callback: labels at their projected positions. Returns labels drawn."""
    if blf is None:
        import blf
        from bpy_extras.view3d_utils import location_3d_to_region_2d as to_region
    props = context.scene.poseforge
    geometry = state.overlay_for(context.scene)
    if geometry is None or not props.show_labels:
        return 0
    layers = visible_layers(props)
    region, rv3d = context.region, context.region_data
    font = 0
    blf.size(font, 15.0 * bpy.context.preferences.system.ui_scale)
    drawn = 0
    for layer, position, text in geometry.labels:
        if layer not in layers:
            continue
        xy = to_region(region, rv3d, tuple(float(v) for v in position))
        if xy is None:
            continue
        blf.color(font, *geometry.colors[layer])
        blf.position(font, float(xy[0]) + 6.0, float(xy[1]) + 6.0, 0.0)
        blf.draw(font, text)
        drawn += 1
    return drawn


def _safe(fn):
    def call():
        context = bpy.context
        if getattr(context.scene, "poseforge", None) is None:
            return
        try:
            fn(context)
        except Exception as e:  # a drawing error must never break the viewport
            print(f"poseforge overlay: {type(e).__name__}: {e}")
    return call


def add_handlers() -> bool:
    """Add the draw handlers (interactive sessions only); True when added."""
    if bpy.app.background or _HANDLES:
        return False
    _HANDLES.append(bpy.types.SpaceView3D.draw_handler_add(_safe(draw_lines), (), "WINDOW", "POST_VIEW"))
    _HANDLES.append(bpy.types.SpaceView3D.draw_handler_add(_safe(draw_labels), (), "WINDOW", "POST_PIXEL"))
    return True


def remove_handlers() -> None:
    while _HANDLES:
        bpy.types.SpaceView3D.draw_handler_remove(_HANDLES.pop(), "WINDOW")
