"""Execute one scene spec in Blender and write its raw frame folder.

The folder is exactly what :mod:`pipeline.scene.raw_frame` documents: ``spec.json``,
``rgb.png`` (Cycles path tracing), ``gt.exr`` (planar depth in metres + instance ids),
``amodal/<inst>.exr`` (depth of each target instance alone), the optional IR pair, and
``meta.json`` last.

Ground truth (``ground_truth="raycast"``, the default) comes from Embree ray casting of
the spec's meshes at pixel centres (:class:`pipeline.annotation.raycast_gt.SpecRaycaster`:
no ground-truth renders), in a thread while Blender renders RGB (it lets go of the GIL
meanwhile), so the device that renders RGB never touches it. With
``ground_truth="cycles"`` the same files come from Cycles renders at 1 sample per pixel,
box filter of width 0.01 px and no bounces: the one camera ray per pixel goes through
the pixel centre, so depth and ids are exact and match the ray-cast oracle
(:mod:`pipeline.geometry.raycast`). These passes always render on the CPU, whatever device
renders RGB (``--device``, :mod:`.device`), so ground truth is the same on every machine.

The executor decides nothing random: every value comes from the spec. It runs where
``pipeline`` is importable (the bpy wheel, or ``blender -b -P`` with the repo on
``sys.path``), so geometry shared with ray casting (primitive meshes, the support box)
is built by :mod:`pipeline.geometry.spec_geometry` itself, and every frame conversion is one of
:mod:`pipeline.core.frames`.

Catalog models are imported once per worker (parts joined into one mesh by
:mod:`.catalog_import`), kept as library meshes by a fake user (least recently used
ones dropped beyond ``library_size``), and instanced per spec as new objects sharing
that mesh; material overrides go on object-level slots, so nothing a spec changes
leaks into the library.

Build once, render many: the objects and the support of a scene stay put across its
views (a DR scene's 100 views differ in camera, lights and world only). When a spec's
static content (:func:`pipeline.scene.scene_spec.static_content_key`) equals that of the
scene already built, the executor keeps it and only moves the camera and sets the
view's lights, world and render settings; Cycles' persistent data then keeps its
synced scene and BVH between the renders (the render itself is all that is left of a
view's cost on the Blender side). A spec with other static content, a failure or
:meth:`Executor.clear` rebuild from scratch. ``reuse=False`` restores the old path
(every spec built from scratch, no persistent data): the reference the tests compare
against, pixel for pixel.
"""
import math
import os
import tempfile
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import bpy
import numpy as np

from pipeline.core import frames
from pipeline.core.io_utils import atomic_path, write_json
from pipeline.geometry.raycast import projected_bbox
from pipeline.geometry.spec_geometry import primitive_mesh, support_mesh
from pipeline.scene.raw_frame import (
    GROUND_TRUTH_METHODS,
    META_FILE,
    read_exr_channels,
    write_exr_channels,
)
from pipeline.scene.scene_spec import SceneSpec, static_content_key

from .catalog_import import import_joined_mesh
from .device import configure_device, use_cpu_for_ground_truth, use_render_device
from .materials import PROP_PROJECTED_UVS, add_projected_uvs, build_material
from .scene_utils import blender_matrix, camera_from_K, ram_dir, render_border

#: Catalog models kept imported per worker (least recently used ones are dropped): plans
#: render one object's views in a row, so a few models cover the occluder pool too.
DEFAULT_LIBRARY_SIZE = 16
SCENE_COLLECTION = "pf_scene"
_BLENDER_LIGHT_TYPES = {"point": "POINT", "area": "AREA", "sun": "SUN", "spot": "SPOT"}


def check_render_settings(render) -> None:
    """Refuse render settings this executor cannot honour (``ValueError`` naming them)."""
    if str(render.engine).upper() != "CYCLES":
        raise ValueError(f"render.engine {render.engine!r}: the executor renders RGB with CYCLES only")
    if render.denoiser and str(render.denoiser).upper() not in ("OIDN", "OPENIMAGEDENOISE"):
        raise ValueError(f"render.denoiser {render.denoiser!r}: use OIDN or null")
    if int(render.samples) < 1:
        raise ValueError(f"render.samples must be >= 1, got {render.samples}")


class Executor:
    """Builds and renders scene specs in the current Blender session, one after the other.

    ``threads``: Cycles CPU threads (``None`` = all cores); ``device``: a
    :data:`pipeline.jobs.devices.DEVICE_CHOICES` word for RGB and IR renders (ground
    truth never renders on it: ray cast, or Cycles passes on the CPU); ``gpu_index``: the one GPU of the backend this
    executor uses (``None``: all it sees). The executor owns the session: it starts from
    factory settings, so it must be the only user of ``bpy``. ``ground_truth``: ``raycast``
    (default: Embree ray casting of the spec's meshes,
    :func:`pipeline.annotation.raycast_ground_truth`; no GT renders) or ``cycles`` (1-spp
    Cycles passes on the CPU).
    ``reuse``: keep the built objects and support for the next spec when its static
    content is the same (only the camera, lights and world change) and keep Cycles'
    data between renders; ``False``: build every spec from scratch.
    """

    def __init__(self, threads=None, library_size: int = DEFAULT_LIBRARY_SIZE, device: str = "auto", gpu_index=None,
                 ground_truth: str = GROUND_TRUTH_METHODS[0], reuse: bool = True):
        if ground_truth not in GROUND_TRUTH_METHODS:
            raise ValueError(f"ground truth {ground_truth!r}: use one of {', '.join(GROUND_TRUTH_METHODS)}")
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self.scene = bpy.context.scene
        self.threads = threads
        self.ground_truth = ground_truth
        self.requested_device, self.gpu_index = device, gpu_index
        self.library_size = max(1, int(library_size))
        # absolute mesh_path → library mesh (fake user), least recently used first
        self._library = OrderedDict()
        self.imports = 0  # GLB imports done (cache misses), for meta and tests
        self.reuse = bool(reuse)
        #: static_content_key of the objects and support now built (None: nothing kept)
        self._built_key = None
        self._built_models = set()  # library keys the built scene uses (kept on eviction)
        self._raycaster = None  # the ray-cast scenes of the built static content (raycast GT)
        self._target_scenes = None  # targets alone, kept across scenes (raycast GT; made on first use)
        self.camera = None
        self.lights = []
        self._gt_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pf_raycast_gt")
        self._setup_session()

    # --- session-wide state -----------------------------------------------------------
    def _setup_session(self):
        sc = self.scene
        sc.render.engine = "CYCLES"
        #: the device record of every frame's meta (``render_device``)
        self.device = configure_device(sc, self.requested_device, self.gpu_index)
        sc.cycles.use_adaptive_sampling = False
        sc.cycles.use_animated_seed = False
        if self.threads:
            sc.render.threads_mode = "FIXED"
            sc.render.threads = int(self.threads)
        sc.render.use_motion_blur = False
        # Keep Cycles' synced scene and BVH between renders: views of one built scene
        # (camera, lights, world changing) then skip the geometry sync.
        sc.render.use_persistent_data = self.reuse
        sc.render.film_transparent = False
        sc.render.use_file_extension = False
        for prop in dir(sc.render):  # no date / render time / host in files: reruns are byte-identical
            if prop.startswith("use_stamp"):
                setattr(sc.render, prop, False)
        sc.view_settings.view_transform = "Standard"
        sc.view_settings.look = "None"
        sc.view_settings.gamma = 1.0
        sc.display_settings.display_device = "sRGB"
        img = sc.render.image_settings
        img.media_type = "IMAGE"
        img.file_format = "PNG"
        img.color_mode = "RGB"
        img.color_depth = "8"
        img.compression = 15
        vl = sc.view_layers[0]
        vl.use_pass_z = True
        vl.use_pass_object_index = True
        self.world = bpy.data.worlds.new("pf_world")
        self.world.use_fake_user = True
        sc.world = self.world
        self.scene_coll = bpy.data.collections.new(SCENE_COLLECTION)
        sc.collection.children.link(self.scene_coll)
        self._setup_gt_compositor()

    def _setup_gt_compositor(self):
        """Compositor writing the Depth and Object Index passes as single-layer EXRs
        (multilayer EXR fails when the pixel aspect is not 1)."""
        ng = bpy.data.node_groups.new("pf_gt", "CompositorNodeTree")
        ng.use_fake_user = True
        self.scene.compositing_node_group = ng
        rl = ng.nodes.new("CompositorNodeRLayers")
        fo = ng.nodes.new("CompositorNodeOutputFile")
        fo.format.media_type = "IMAGE"
        fo.format.file_format = "OPEN_EXR"
        fo.format.color_depth = "32"
        fo.format.exr_codec = "NONE"  # read back at once and rewritten compressed
        fo.file_name = "pass_"
        fo.file_output_items.new("FLOAT", "depth")
        fo.file_output_items.new("FLOAT", "index")
        ng.links.new(rl.outputs["Depth"], fo.inputs["depth"])
        ng.links.new(rl.outputs["Object Index"], fo.inputs["index"])
        self.gt_output = fo

    # --- per-spec build -------------------------------------------------------------------
    def clear(self, keep_models: set = frozenset()):
        """Remove every per-spec object, evict library models beyond the cache size (never
        one in ``keep_models``) and purge orphan data (keeps memory flat); the next spec
        is built from scratch."""
        for obj in list(self.scene_coll.objects):
            bpy.data.objects.remove(obj, do_unlink=True)
        self._evict_library(set(keep_models))
        self.scene.camera = None
        self.camera, self.lights = None, []
        self._built_key, self._built_models, self._raycaster = None, set(), None
        self._fresh_render_session()
        bpy.data.orphans_purge(do_local_ids=True, do_linked_ids=True, do_recursive=True)

    def _link(self, obj):
        self.scene_coll.objects.link(obj)
        return obj

    def _library_mesh(self, mesh_path: str):
        """The mesh of a catalog GLB, imported once (parts joined, canonical frame in
        Blender axes, by :mod:`.catalog_import`) and kept by a fake user."""
        key = os.path.abspath(mesh_path)
        if key in self._library:
            self._library.move_to_end(key)
            return self._library[key]
        if not os.path.isfile(key):
            raise FileNotFoundError(f"{key}: catalog model not found")
        mesh = import_joined_mesh(key)
        mesh.name = f"pf_lib:{os.path.basename(os.path.dirname(key))}"
        mesh.use_fake_user = True  # survives the purges between specs
        if len(mesh.materials) == 0:
            mesh.materials.append(None)  # a slot for per-spec overrides
        self._library[key] = mesh
        self.imports += 1
        return mesh

    def _evict_library(self, keep: set):
        """Drop least recently used models beyond ``library_size`` (never one in ``keep``);
        their meshes, materials and images go with the next orphan purge."""
        for key in list(self._library):
            if len(self._library) <= self.library_size:
                break
            if key not in keep:
                self._library.pop(key).use_fake_user = False

    def _mesh_object(self, name, verts_blender, faces, smooth=False):
        me = bpy.data.meshes.new(name)
        me.from_pydata(np.asarray(verts_blender, dtype=np.float64).tolist(), [], np.asarray(faces).tolist())
        me.update()
        if smooth:
            me.shade_smooth()
            me.set_sharp_from_angle(angle=math.radians(30.0))
        me.materials.append(None)
        return self._link(bpy.data.objects.new(name, me))

    @staticmethod
    def _assign_material(obj, mat):
        if mat is None:
            return
        if mat.get(PROP_PROJECTED_UVS):  # image textures need UVs (per-spec meshes only)
            add_projected_uvs(obj)
        for slot in obj.material_slots:
            slot.link = "OBJECT"  # object-level: the (possibly shared) mesh keeps its own
            slot.material = mat

    def _build_objects(self, spec):
        self.instances = {}  # instance id → [objects]
        for o in spec.objects:
            M = frames.gltf_to_blender_transform(o.T_world_object)
            mat = build_material(o.material, f"pf_mat_{o.instance_id}")
            objs = []
            if o.source == "catalog":
                obj = self._link(bpy.data.objects.new(f"pf_{o.instance_id}_{o.catalog_id}", self._library_mesh(o.mesh_path)))
                obj.matrix_world = blender_matrix(M)
                objs.append(obj)
            else:
                m = primitive_mesh(o.shape, o.size)
                obj = self._mesh_object(f"pf_{o.instance_id}_{o.shape}", frames.gltf_to_blender_points(m.vertices),
                                        m.faces, smooth=o.shape != "box")
                obj.matrix_world = blender_matrix(M)
                objs.append(obj)
            for obj in objs:
                obj.pass_index = int(o.instance_id)
                self._assign_material(obj, mat)
            self.instances[int(o.instance_id)] = objs
        self.support = None
        if spec.support is not None:
            m = support_mesh(spec)  # world coordinates, top face at y = height
            self.support = self._mesh_object("pf_support", frames.gltf_to_blender_points(m.vertices), m.faces)
            self.support.pass_index = 0
            self._assign_material(self.support, build_material(spec.support.material, "pf_mat_support"))

    def _build_camera(self, spec):
        """The spec's camera: made once per built scene, then only moved and re-shaped."""
        cam = spec.camera
        if self.camera is None:
            self.camera = self._link(bpy.data.objects.new("pf_camera", bpy.data.cameras.new("pf_camera")))
        data = self.camera.data
        data.clip_start, data.clip_end = float(cam.clip_start), float(cam.clip_end)
        camera_from_K(data, self.scene.render, cam.K, cam.width, cam.height)
        self.camera.matrix_world = blender_matrix(frames.opencv_camera_to_blender_matrix_world(cam.T_world_cam))
        self.scene.camera = self.camera

    def _build_world(self, spec):
        nt = self.world.node_tree
        bg = next(n for n in nt.nodes if n.type == "BACKGROUND")
        color = list(spec.world.get("color", [0.05, 0.05, 0.05]))
        bg.inputs["Color"].default_value = (*map(float, color[:3]), 1.0)
        bg.inputs["Strength"].default_value = float(spec.world.get("strength", 1.0))

    def _remove_lights(self):
        """Drop the previous view's lights, data included (so the next ones get the same
        names as in a scene built from scratch)."""
        for obj in self.lights:
            data = obj.data
            bpy.data.objects.remove(obj, do_unlink=True)
            bpy.data.lights.remove(data)
        self.lights = []

    def _build_lights(self, spec):
        self._remove_lights()
        for i, light in enumerate(spec.lights):
            kind = _BLENDER_LIGHT_TYPES.get(light.kind)
            if kind is None:
                raise ValueError(f"unknown light kind {light.kind!r} (point | area | sun | spot)")
            data = bpy.data.lights.new(f"pf_light_{i}", kind)
            data.energy = float(light.power)
            data.color = tuple(float(c) for c in light.color[:3])
            if kind == "SUN":
                data.angle = float(light.size)
            elif kind == "AREA":
                data.shape = "SQUARE"
                data.size = float(light.size)
            else:
                data.shadow_soft_size = float(light.size)
            obj = self._link(bpy.data.objects.new(f"pf_light_{i}", data))
            obj.matrix_world = blender_matrix(frames.light_to_blender_matrix_world(light.T_world_light))
            self.lights.append(obj)

    # --- render calls ----------------------------------------------------------------------
    def _render(self):
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        return time.perf_counter() - t0

    def _rgb_settings(self, spec):
        sc, r = self.scene, spec.render
        sc.render.use_compositing = False
        sc.cycles.samples = int(r.samples)
        sc.cycles.seed = int(r.seed)
        sc.cycles.max_bounces = int(r.max_bounces)
        sc.cycles.pixel_filter_type = "BLACKMAN_HARRIS"
        sc.cycles.filter_width = 1.5
        sc.render.use_border = False
        sc.cycles.use_denoising = bool(r.denoiser)
        if r.denoiser:
            # OIDN: the only CPU denoiser (checked above); on the GPU where Cycles offers it
            sc.cycles.denoiser = "OPENIMAGEDENOISE"
        use_render_device(sc, self.device)
        sc.view_settings.exposure = float(r.exposure)

    def _render_rgb(self, spec, path: Path) -> float:
        sc = self.scene
        self._rgb_settings(spec)
        t = self._render()
        # Blender stamps render times and dates into PNG text chunks; re-encode the pixels
        # alone so a re-render is byte-identical.
        from PIL import Image

        with tempfile.TemporaryDirectory(prefix="pf_rgb_", dir=ram_dir()) as tmp_dir:
            raw = os.path.join(tmp_dir, "rgb.png")
            bpy.data.images["Render Result"].save_render(raw, scene=sc)
            with Image.open(raw) as im:
                pixels = np.asarray(im.convert("RGB"))
        with atomic_path(path) as tmp:
            Image.fromarray(pixels).save(tmp, format="PNG")
        return t

    def _gt_settings(self, seed):
        sc = self.scene
        use_cpu_for_ground_truth(sc)
        sc.render.use_compositing = True
        sc.cycles.samples = 1
        sc.cycles.seed = int(seed)
        sc.cycles.max_bounces = 0
        sc.cycles.pixel_filter_type = "BOX"
        sc.cycles.filter_width = 0.01
        sc.render.use_border = False
        sc.cycles.use_denoising = False

    def _render_gt(self, tmp_dir: Path):
        """One ground-truth render → planar depth ``(h, w) float32`` m (0 = none) and ids."""
        self.gt_output.directory = str(tmp_dir)
        t = self._render()
        depth = read_exr_channels(_written(tmp_dir, "pass_depth"))["R"]
        index = read_exr_channels(_written(tmp_dir, "pass_index"))["R"]
        depth = np.where(np.isfinite(depth) & (depth < 1e5), depth, 0.0).astype(np.float32)
        index = np.where(depth > 0, np.rint(index), 0.0).astype(np.float32)
        return depth, index, t

    def _set_camera_visibility(self, visible_objects):
        for obj in self.scene_coll.objects:
            if obj.type == "MESH":
                obj.visible_camera = obj in visible_objects

    @staticmethod
    def _projected_box(objs, cam):
        """Pixel box ``(x0, y0, x1, y1)`` holding the image of ``objs`` (their bounding
        boxes projected, 2 px margin; the whole image when a box reaches behind the
        camera), ``None`` when they are behind it (:func:`pipeline.geometry.raycast.projected_bbox`):
        an amodal pass renders that box alone, the rest of its image would stay empty."""
        corners = [np.asarray(obj.matrix_world, dtype=np.float64) @ np.append(np.asarray(c, dtype=np.float64), 1.0)
                   for obj in objs for c in obj.bound_box]
        pts = frames.blender_to_gltf_points(np.asarray(corners)[:, :3])
        T_cam_world = frames.invert_transform(np.asarray(cam.T_world_cam, dtype=np.float64))
        return projected_bbox(np.asarray(cam.K, dtype=np.float64), T_cam_world[:3, :3], T_cam_world[:3, 3], pts,
                              int(cam.width), int(cam.height))

    def _write_cycles_gt(self, spec, passes, out: Path, render_passes: dict) -> float:
        """Ground truth by 1-spp Cycles renders on the CPU: ``gt.exr`` (depth + ids) and one
        ``amodal/<inst>.exr`` per target (rendered alone, within its projected box: the
        same pixels as a full render). Returns the seconds spent reading passes back and
        writing files (render calls go into ``render_passes``)."""
        t_write = 0.0
        with tempfile.TemporaryDirectory(prefix="pf_gt_", dir=ram_dir()) as tmp:
            tmp = Path(tmp)
            self._gt_settings(spec.render.seed)
            if passes & {"depth", "instance"}:
                t0 = time.perf_counter()
                depth, index, render_passes["gt"] = self._render_gt(tmp)
                write_exr_channels(out / "gt.exr", {"depth": depth, "instance": index})
                t_write += time.perf_counter() - t0 - render_passes["gt"]
            if "amodal" in passes:
                render_passes["amodal"] = 0.0
                t0 = time.perf_counter()
                cam = spec.camera
                for o in spec.targets:
                    alone = self.instances[int(o.instance_id)]
                    self._set_camera_visibility(set(alone))
                    roi = self._projected_box(alone, cam)
                    if roi is not None and roi[0] < roi[2] and roi[1] < roi[3]:
                        render_border(self.scene.render, roi, cam.width, cam.height)
                        depth, _, t = self._render_gt(tmp)
                        render_passes["amodal"] += t
                    else:  # nowhere in the image: nothing to render
                        depth = np.zeros((int(cam.height), int(cam.width)), dtype=np.float32)
                    write_exr_channels(out / "amodal" / f"{int(o.instance_id)}.exr", {"depth": depth})
                render_border(self.scene.render, None, cam.width, cam.height)
                self._set_camera_visibility(set(self.scene_coll.objects))
                t_write += time.perf_counter() - t0 - render_passes["amodal"]
        return t_write

    def _start_raycast_gt(self, spec, passes):
        """Start ray casting the ground truth of ``spec`` in a thread, from the ray-cast
        scenes of the built static content (made once per scene), and return its future
        (``None`` when no ground-truth pass is asked for). Blender lets go of the GIL while
        it renders, so the casting runs beside the RGB render (on a GPU machine it costs
        the frame nothing); it touches no Blender data."""
        from pipeline.annotation.raycast_gt import SpecRaycaster, TargetScenes

        if not passes & {"depth", "instance", "amodal"}:
            return None
        if self._target_scenes is None:
            self._target_scenes = TargetScenes()
        if self._raycaster is None:
            self._raycaster = SpecRaycaster(spec, self._target_scenes)
        raycaster = self._raycaster

        def cast():
            t0 = time.perf_counter()
            result = raycaster.ground_truth(spec, amodal="amodal" in passes)
            return result, time.perf_counter() - t0

        return self._gt_thread.submit(cast)

    @staticmethod
    def _write_raycast_gt(future, passes, out: Path, render_passes: dict) -> float:
        """Wait for the ray casting of :meth:`_start_raycast_gt` and write the same files
        as :meth:`_write_cycles_gt`; its own seconds go into ``render_passes["gt_raycast"]``
        (not Blender render time), waiting and writing are returned."""
        if future is None:
            return 0.0
        t0 = time.perf_counter()
        (depth, index, amodal), render_passes["gt_raycast"] = future.result()
        if passes & {"depth", "instance"}:
            write_exr_channels(out / "gt.exr", {"depth": depth, "instance": index})
        for inst, d in amodal.items():
            write_exr_channels(out / "amodal" / f"{int(inst)}.exr", {"depth": d})
        return time.perf_counter() - t0

    # --- the whole spec ---------------------------------------------------------------------
    @staticmethod
    def _catalog_models(spec: SceneSpec) -> set:
        return {os.path.abspath(o.mesh_path) for o in spec.objects if o.source == "catalog"}

    def _build_static(self, spec: SceneSpec, spec_dict: dict | None = None) -> bool:
        """Objects and support of ``spec`` (``spec_dict``: its ``to_dict()``, when made
        already): kept when they are those already built (returns ``True``), else
        everything is cleared and built anew (``False``)."""
        key = static_content_key(spec, spec_dict)
        if self.reuse and key == self._built_key:
            return True
        self.clear(keep_models=self._built_models)
        self._build_objects(spec)
        self._built_key, self._built_models = key, self._catalog_models(spec)
        return False

    def _fresh_render_session(self):
        """Drop Cycles' persistent data (switching the option off frees it): a scene built
        anew is then synced from nothing, exactly as without persistent data (a session
        updated from another scene's objects renders some pixels differently)."""
        self.scene.render.use_persistent_data = False
        self.scene.render.use_persistent_data = self.reuse

    def _build_view(self, spec: SceneSpec) -> None:
        """What changes from view to view: camera, world and lights (no render settings)."""
        self._build_camera(spec)
        self._build_world(spec)
        self._build_lights(spec)

    def save_blend(self, spec_dict: dict, path) -> None:
        """Build ``spec_dict`` with its RGB render settings and save the scene as a
        ``.blend`` (images packed) at ``path``, rendering nothing: what plain Blender
        renders from that file is the floor this executor is measured against
        (``bench/bench_floor.py``)."""
        spec = SceneSpec.from_dict(spec_dict)
        check_render_settings(spec.render)
        self.clear(keep_models=self._built_models)
        try:
            self._build_static(spec)
            self._build_view(spec)
            self._rgb_settings(spec)
            bpy.ops.file.pack_all()
            bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, compress=False)
        finally:
            self.clear(keep_models=self._catalog_models(spec))

    def execute(self, spec_dict: dict, out_dir) -> dict:
        """Build, render and write one spec into ``out_dir``; returns the frame's meta.

        ``spec_dict``: a :meth:`SceneSpec.to_dict` dict. ``meta.json`` is written last.
        Timings (seconds): ``build``, ``render`` (Blender's render calls only, per pass in
        ``render_passes``, which also holds ``gt_raycast``: the ray casting, in a thread
        beside the RGB render), ``write`` (reading passes back, waiting for the casting,
        writing files), ``total``;
        ``scene_reused``: the objects and support were those of the previous spec (kept,
        not rebuilt). After a failure the scene is cleared, so the next spec starts afresh.
        """
        t_start = time.perf_counter()
        spec = SceneSpec.from_dict(spec_dict)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        passes = set(spec.passes)
        check_render_settings(spec.render)
        timings = {"build": 0.0, "render": 0.0, "write": 0.0}
        render_passes = {}
        imports_before = self.imports
        try:
            normalized = spec.to_dict()  # one dict for the scene key and spec.json
            reused = self._build_static(spec, normalized)
            self._build_view(spec)
            timings["build"] = time.perf_counter() - t_start
            t_write = 0.0

            t0 = time.perf_counter()
            write_json(out / "spec.json", normalized)
            t_write += time.perf_counter() - t0
            raycast = self._start_raycast_gt(spec, passes) if self.ground_truth == "raycast" else None
            if "rgb" in passes:
                t0 = time.perf_counter()
                render_passes["rgb"] = self._render_rgb(spec, out / "rgb.png")
                t_write += time.perf_counter() - t0 - render_passes["rgb"]
            if self.ground_truth == "raycast":
                t_write += self._write_raycast_gt(raycast, passes, out, render_passes)
            else:
                t_write += self._write_cycles_gt(spec, passes, out, render_passes)
            if "ir" in passes:
                from .ir import render_ir_pair

                t0 = time.perf_counter()
                use_render_device(self.scene, self.device)
                render_passes["ir"] = render_ir_pair(spec, out)["render"]
                t_write += time.perf_counter() - t0 - render_passes["ir"]
            timings["render"] = sum(v for k, v in render_passes.items() if k != "gt_raycast")
            timings["write"] = t_write
            timings["total"] = time.perf_counter() - t_start
            meta = {
                "key": spec.key,
                "blender_version": bpy.app.version_string,
                "engine": "CYCLES",
                "render_device": self.device,
                "ground_truth": self.ground_truth,
                "passes": sorted(passes),
                "instances": sorted(self.instances),
                "targets": sorted(int(o.instance_id) for o in spec.targets),
                "library_imports": self.imports - imports_before,
                "scene_reused": reused,
                "timings": {k: round(v, 6) for k, v in timings.items()},
                "render_passes": {k: round(v, 6) for k, v in render_passes.items()},
            }
            write_json(out / META_FILE, meta)
            return meta
        except BaseException:
            self.clear(keep_models=self._catalog_models(spec))
            raise
        finally:
            if not self.reuse:
                self.clear(keep_models=self._catalog_models(spec))


def _written(folder: Path, stem: str) -> Path:
    """The file a File Output node wrote for ``stem`` (with or without ``.exr``, as
    ``render.use_file_extension`` decides)."""
    plain = folder / stem
    return plain if plain.exists() else folder / f"{stem}.exr"

