"""Render the active-stereo IR pair of an already-built scene (``ir_left.png`` /
``ir_right.png``, 16-bit grey, linear) as :mod:`pipeline.scene.raw_frame` expects.

The projector is a spot light at the spec's ``T_left_projector`` whose light shader
looks up the dot pattern: in a light's node tree, Texture Coordinate › Normal is the
direction from the light to the shaded point in the light's local axes (measured in
Blender 5.0: local −z forward, +y up), so the pattern pixel is that direction projected
through ``K_projector``, exactly as a pinhole projector would. Scene lights and the world
are dimmed by ``ambient_scale`` (indoor light carries little near-infrared). Everything
this module changes in the scene is restored afterwards.
"""
import math
import os
import tempfile
import time
from pathlib import Path

import bpy
import numpy as np

from pipeline.core import frames
from pipeline.core.io_utils import atomic_path
from pipeline.scene.scene_spec import SceneSpec

from .scene_utils import blender_matrix, camera_from_K, ram_dir

_PREFIX = "pf_ir_"


def _projector_light(ir, T_world_projector):
    """A spot light whose emission is the pattern image seen through ``K_projector``."""
    img = bpy.data.images.load(os.path.abspath(ir.pattern), check_existing=True)
    img.colorspace_settings.name = "Non-Color"
    h, w = img.size[1], img.size[0]
    K = np.asarray(ir.K_projector, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]

    data = bpy.data.lights.new(_PREFIX + "projector", "SPOT")
    data.energy = float(ir.projector_power)
    data.spot_size = math.pi          # the pattern's own extent limits the light, not the cone
    data.spot_blend = 0.0
    data.shadow_soft_size = 0.0       # a point source: sharp dots and sharp shadows
    data.use_nodes = True
    nt = data.node_tree
    emission = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeEmission")
    coords = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(coords.outputs["Normal"], sep.inputs[0])

    def math_node(op, a, b=None, c=None):
        n = nt.nodes.new("ShaderNodeMath")
        n.operation = op
        for i, v in enumerate((a, b, c)):
            if v is None:
                continue
            if isinstance(v, (int, float)):
                n.inputs[i].default_value = float(v)
            else:
                nt.links.new(v, n.inputs[i])
        return n.outputs[0]

    # OpenCV ray of the local direction (Lx, Ly, Lz): (Lx / −Lz, −Ly / −Lz, 1).
    neg_z = math_node("MULTIPLY", sep.outputs["Z"], -1.0)
    a = math_node("DIVIDE", sep.outputs["X"], neg_z)
    b = math_node("DIVIDE", sep.outputs["Y"], neg_z)      # = −y_cv
    # u = cx + fx a, v = cy − fy b (pixels, centres at integers); Blender's image V runs
    # bottom → top: U = (u + 0.5) / w, V = 1 − (v + 0.5) / h.
    U = math_node("MULTIPLY_ADD", a, fx / w, (cx + 0.5) / w)
    V = math_node("MULTIPLY_ADD", b, fy / h, 1.0 - (cy + 0.5) / h)
    # Directions behind the projector (−Lz ≤ 0) would wrap around: push them off the image.
    behind = math_node("LESS_THAN", neg_z, 1e-6)
    U = math_node("MULTIPLY_ADD", behind, 10.0, U)
    uv = nt.nodes.new("ShaderNodeCombineXYZ")
    nt.links.new(U, uv.inputs["X"])
    nt.links.new(V, uv.inputs["Y"])
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    tex.interpolation = "Linear"
    tex.extension = "CLIP"            # no light outside the pattern
    nt.links.new(uv.outputs[0], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], emission.inputs["Color"])
    obj = bpy.data.objects.new(_PREFIX + "projector", data)
    obj.matrix_world = blender_matrix(frames.opencv_camera_to_blender_matrix_world(T_world_projector))
    return obj


class _Saved:
    """Remembers attributes and puts them back (the executor's scene must be left as found)."""

    def __init__(self):
        self.items = []

    def set(self, owner, attr, value):
        self.items.append((owner, attr, getattr(owner, attr)))
        setattr(owner, attr, value)

    def restore(self):
        for owner, attr, value in reversed(self.items):
            setattr(owner, attr, value)


def _render_grey16(scene, path: Path) -> float:
    """Render the current camera, write a 16-bit grey PNG at ``path`` (atomic, pixels
    only); returns the render seconds."""
    from PIL import Image

    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    t = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix=_PREFIX, dir=ram_dir()) as tmp:
        raw = os.path.join(tmp, "ir.png")
        bpy.data.images["Render Result"].save_render(raw, scene=scene)
        with Image.open(raw) as im:
            pixels = np.asarray(im)
    if pixels.ndim == 3:
        pixels = pixels[..., 0]
    with atomic_path(path) as tmp:
        Image.fromarray(pixels.astype(np.uint16)).save(tmp, format="PNG")
    return t


def render_ir_pair(spec, frame_dir):
    """Render ``ir_left.png`` and ``ir_right.png`` of the scene built in the current
    Blender session into ``frame_dir``; returns timings in seconds (``setup``,
    ``render_left``, ``render_right``, ``render``, ``write``, ``total``).

    ``spec``: the :meth:`SceneSpec.to_dict` dict (or a :class:`SceneSpec`) whose ``ir``
    section describes the cameras and the projector.
    """
    t_start = time.perf_counter()
    if isinstance(spec, dict):
        spec = SceneSpec.from_dict(spec)
    ir = spec.ir
    if ir is None:
        raise ValueError("scene spec has no ir section")
    frame_dir = Path(frame_dir)
    sc = bpy.context.scene
    T_world_left = np.asarray(spec.camera.T_world_cam, dtype=np.float64) @ np.asarray(ir.T_cam_left, dtype=np.float64)
    poses = {
        "ir_left": T_world_left,
        "ir_right": T_world_left @ np.asarray(ir.T_left_right, dtype=np.float64),
    }
    saved = _Saved()
    created = []
    timings = {"render_left": 0.0, "render_right": 0.0}
    try:
        r = sc.render
        for attr, value in (("use_compositing", False), ("pixel_aspect_x", 1.0), ("pixel_aspect_y", 1.0),
                            ("resolution_x", r.resolution_x), ("resolution_y", r.resolution_y),
                            ("resolution_percentage", 100), ("use_file_extension", False)):
            saved.set(r, attr, value)
        for attr, value in (("samples", int(ir.samples)), ("use_denoising", False),
                            ("max_bounces", int(spec.render.max_bounces)), ("seed", int(spec.render.seed)),
                            ("pixel_filter_type", "BLACKMAN_HARRIS"), ("filter_width", 1.5),
                            ("use_adaptive_sampling", False)):
            saved.set(sc.cycles, attr, value)
        saved.set(sc.view_settings, "view_transform", "Raw")      # linear sensor response
        saved.set(sc.view_settings, "look", "None")
        saved.set(sc.view_settings, "exposure", 0.0)
        saved.set(sc.view_settings, "gamma", 1.0)
        img = r.image_settings
        saved.set(img, "media_type", "IMAGE")
        saved.set(img, "file_format", "PNG")
        saved.set(img, "color_mode", "BW")
        saved.set(img, "color_depth", "16")
        saved.set(sc, "camera", sc.camera)
        # Ambient infrared: every scene light and the world, dimmed.
        for obj in sc.objects:
            if obj.type == "LIGHT":
                saved.set(obj.data, "energy", obj.data.energy * float(ir.ambient_scale))
        if sc.world is not None and sc.world.node_tree is not None:
            for node in sc.world.node_tree.nodes:
                if node.type == "BACKGROUND":
                    sock = node.inputs["Strength"]
                    saved.set(sock, "default_value", sock.default_value * float(ir.ambient_scale))
        T_world_proj = T_world_left @ np.asarray(ir.T_left_projector, dtype=np.float64)
        projector = _projector_light(ir, T_world_proj)
        sc.collection.objects.link(projector)
        created.append(projector)
        cams = {}
        for side, T in poses.items():
            data = bpy.data.cameras.new(_PREFIX + side)
            data.clip_start, data.clip_end = float(spec.camera.clip_start), float(spec.camera.clip_end)
            obj = bpy.data.objects.new(_PREFIX + side, data)
            obj.matrix_world = blender_matrix(frames.opencv_camera_to_blender_matrix_world(T))
            sc.collection.objects.link(obj)
            created.append(obj)
            cams[side] = obj
        timings["setup"] = time.perf_counter() - t_start
        t_io = time.perf_counter()
        for side, cam in cams.items():
            camera_from_K(cam.data, r, ir.K, ir.width, ir.height)
            sc.camera = cam
            timings["render_" + side[3:]] = _render_grey16(sc, frame_dir / f"{side}.png")
        timings["render"] = timings["render_left"] + timings["render_right"]
        timings["write"] = time.perf_counter() - t_io - timings["render"]
    finally:
        saved.restore()
        for obj in created:
            data = obj.data
            bpy.data.objects.remove(obj, do_unlink=True)
            if isinstance(data, bpy.types.Light):
                bpy.data.lights.remove(data)
            elif isinstance(data, bpy.types.Camera):
                bpy.data.cameras.remove(data)
    timings["total"] = time.perf_counter() - t_start
    return timings
