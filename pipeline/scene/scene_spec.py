"""Scene specs: the plain-data description of one rendered frame.

Planning (:mod:`pipeline.planning`) makes specs; ``blender_addon`` executes them and
decides nothing random itself, so a spec re-rendered gives the same ground truth.
A spec is JSON-serializable; :data:`SPEC_VERSION` is bumped on any incompatible change.

Conventions (see :mod:`pipeline.core.frames`): world frame y up, metres; every
``T_world_*`` is a ``(4, 4)`` list of lists mapping local → world; cameras use OpenCV
axes; object meshes are in their canonical frame.

Layout (``to_dict``)::

    {
      "spec_version": 1,
      "frame": {"split": "test", "scene_id": 1, "im_id": 0, "tags": {...}},
      "camera": {"K": 3x3, "width": 640, "height": 480, "T_world_cam": 4x4,
                 "clip_start": 0.01, "clip_end": 100.0},
      "objects": [ObjectSpec, ...],       # targets, occluders, distractors
      "support": SurfaceSpec | null,      # the surface the targets rest on
      "world": {"color": [r, g, b], "strength": s},
      "lights": [LightSpec, ...],
      "render": {"engine": "CYCLES", "samples": 16, "denoiser": "OIDN" | null,
                 "seed": 0, "max_bounces": 4, "exposure": 0.0},
      "passes": ["rgb", "depth", "instance", "amodal"],
      "ir": IRSpec | null                 # active-stereo IR pair (sensor simulation)
    }
"""
from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, field, fields, is_dataclass

import numpy as np

from ..core.errors import InputError
from .frame_key import frame_key_of

SPEC_VERSION = 1

#: Passes an executor can write. ``depth`` is planar z in metres from a ground-truth
#: render (1 spp, box filter), ``instance`` the visible instance id per pixel
#: (0 = none), ``amodal`` one full-silhouette mask per target instance.
KNOWN_PASSES = ("rgb", "depth", "instance", "amodal", "ir")

ROLES = ("target", "occluder", "distractor")


def _mat(value, shape, name):
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise InputError(f"scene spec field {name} must be a finite {shape} array, got {arr.shape}")
    return arr.tolist()


@dataclass
class MaterialSpec:
    """A material: ``kind`` is ``"asset"`` (keep the model's own textures),
    ``"principled"`` (flat PBR values) or ``"procedural"`` (a CC-Textures-like preset,
    e.g. ``wood``, ``metal``, ``fabric``, ``tiles``, ``concrete``, ``marble``, ``plastic``,
    ``paper``, with its parameters — colours, scales, roughness — all drawn by the
    planner). ``params`` keys are preset-specific and documented in
    :mod:`pipeline.planning.materials`."""

    kind: str = "asset"
    preset: str | None = None
    params: dict = field(default_factory=dict)


@dataclass
class ObjectSpec:
    """One object in the scene.

    ``instance_id`` is 1-based and unique in the frame (the value in the ``instance``
    pass). ``source`` is ``"catalog"`` (``mesh_path`` is the catalog's canonical
    ``model.glb``, ``catalog_id`` its id, ``obj_id`` the BOP object id) or
    ``"primitive"`` (``shape`` ``box`` | ``cylinder`` | ``sphere`` with ``size`` the
    full extents in metres along canonical x, y, z).
    """

    instance_id: int
    role: str
    source: str
    T_world_object: list
    catalog_id: str | None = None
    obj_id: int | None = None
    mesh_path: str | None = None
    shape: str | None = None
    size: list | None = None
    material: MaterialSpec = field(default_factory=MaterialSpec)


@dataclass
class SurfaceSpec:
    """The support surface: a thin box whose top face is the plane y = ``height`` of
    the world, ``size`` = [x extent, thickness, z extent] in metres."""

    size: list
    height: float = 0.0
    material: MaterialSpec = field(default_factory=lambda: MaterialSpec(kind="procedural", preset="wood"))


@dataclass
class LightSpec:
    """``kind``: ``point`` | ``area`` | ``sun`` | ``spot``. ``T_world_light``: the light
    looks along its local -z (Blender convention expressed in the y-up world).
    ``power`` in watts (point/area/spot) or irradiance W/m² (sun); ``color`` linear RGB
    (the planner converts colour temperatures); ``size`` metres (area side, point radius)
    or the sun's angular diameter in radians."""

    kind: str
    T_world_light: list
    power: float
    color: list = field(default_factory=lambda: [1.0, 1.0, 1.0])
    size: float = 0.1
    temperature_K: float | None = None


@dataclass
class CameraSpec:
    K: list
    width: int
    height: int
    T_world_cam: list
    clip_start: float = 0.01
    clip_end: float = 100.0


@dataclass
class RenderSpec:
    engine: str = "CYCLES"
    samples: int = 16
    denoiser: str | None = "OIDN"
    seed: int = 0
    max_bounces: int = 4
    exposure: float = 0.0


@dataclass
class IRSpec:
    """Active-stereo IR capture: two IR cameras (left at the depth camera, right at
    ``T_left_right``) and a dot projector at ``T_left_projector``; ``pattern`` is the
    path of a grayscale PNG (made by :mod:`pipeline.sensors`), projected with the
    projector's intrinsics ``K_projector`` / resolution of the pattern image. The left
    IR camera sits at ``T_cam_left`` in the RGB camera (``camera.T_world_cam``)."""

    K: list
    width: int
    height: int
    T_left_right: list
    T_left_projector: list
    K_projector: list
    pattern: str
    projector_power: float = 5.0
    ambient_scale: float = 0.3
    #: ``(4, 4)``: left IR (depth) camera → the spec's RGB camera (OpenCV axes); identity
    #: puts the depth camera at the RGB camera.
    T_cam_left: list = field(default_factory=lambda: np.eye(4).tolist())
    #: Cycles samples of each IR render (no denoiser: sensor noise is added afterwards).
    samples: int = 8


@dataclass
class SceneSpec:
    frame: dict
    camera: CameraSpec
    objects: list
    lights: list
    render: RenderSpec = field(default_factory=RenderSpec)
    support: SurfaceSpec | None = None
    world: dict = field(default_factory=lambda: {"color": [0.05, 0.05, 0.05], "strength": 1.0})
    passes: list = field(default_factory=lambda: ["rgb", "depth", "instance", "amodal"])
    ir: IRSpec | None = None
    spec_version: int = SPEC_VERSION

    # --- conversion -------------------------------------------------------------
    def to_dict(self) -> dict:
        d = _plain(self)
        d = {"spec_version": d.pop("spec_version"), **d}
        return d

    @classmethod
    def from_dict(cls, data: dict) -> SceneSpec:
        data = copy.deepcopy(data)
        version = data.get("spec_version")
        if version != SPEC_VERSION:
            raise InputError(f"scene spec version {version!r} is not supported (this poseforge reads {SPEC_VERSION})")
        try:
            cam = CameraSpec(**data["camera"])
            objects = [
                ObjectSpec(**{**o, "material": MaterialSpec(**o.get("material", {}))}) for o in data["objects"]
            ]
            lights = [LightSpec(**l) for l in data.get("lights", [])]
            support = data.get("support")
            if support is not None:
                support = SurfaceSpec(**{**support, "material": MaterialSpec(**support.get("material", {}))})
            ir = data.get("ir")
            spec = cls(
                frame=data["frame"],
                camera=cam,
                objects=objects,
                lights=lights,
                render=RenderSpec(**data.get("render", {})),
                support=support,
                world=data.get("world", {"color": [0.05, 0.05, 0.05], "strength": 1.0}),
                passes=list(data.get("passes", ["rgb", "depth", "instance", "amodal"])),
                ir=IRSpec(**ir) if ir else None,
            )
        except (KeyError, TypeError) as e:
            raise InputError(f"malformed scene spec: {e}") from None
        spec.validate()
        return spec

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first inconsistent field."""
        _mat(self.camera.K, (3, 3), "camera.K")
        _mat(self.camera.T_world_cam, (4, 4), "camera.T_world_cam")
        if self.camera.width <= 0 or self.camera.height <= 0:
            raise InputError("scene spec camera resolution must be positive")
        ids = [o.instance_id for o in self.objects]
        if len(set(ids)) != len(ids) or any(i <= 0 for i in ids):
            raise InputError(f"scene spec instance ids must be unique and >= 1, got {ids}")
        for o in self.objects:
            _mat(o.T_world_object, (4, 4), f"objects[{o.instance_id}].T_world_object")
            if o.role not in ROLES:
                raise InputError(f"scene spec object {o.instance_id}: unknown role {o.role!r}")
            if o.source == "catalog" and not o.mesh_path:
                raise InputError(f"scene spec object {o.instance_id}: catalog object without mesh_path")
            if o.source == "primitive" and (o.shape not in ("box", "cylinder", "sphere") or not o.size):
                raise InputError(f"scene spec object {o.instance_id}: primitive needs shape box|cylinder|sphere and size")
            if o.source not in ("catalog", "primitive"):
                raise InputError(f"scene spec object {o.instance_id}: unknown source {o.source!r}")
        for p in self.passes:
            if p not in KNOWN_PASSES:
                raise InputError(f"scene spec: unknown pass {p!r} (known: {', '.join(KNOWN_PASSES)})")
        if "ir" in self.passes and self.ir is None:
            raise InputError("scene spec asks for the ir pass but has no ir section")

    # --- helpers ----------------------------------------------------------------
    @property
    def targets(self) -> list:
        return [o for o in self.objects if o.role == "target"]

    @property
    def key(self) -> str:
        """Stable name of the frame: ``<split>/<scene:06d>/<im:06d>``."""
        return frame_key_of(self.frame)


#: The parts of a spec an executor builds once and keeps while the next specs share them
#: (:func:`static_content_key`); everything else (camera, lights, world, render
#: settings, passes, IR) is set per view.
STATIC_PARTS = ("objects", "support")


_ATOMS = (str, int, float, bool, type(None))


def _plain(obj):
    """What :func:`dataclasses.asdict` makes of ``obj`` (dataclasses → dicts, lists,
    tuples and dicts rebuilt, anything else deep-copied), without deep-copying numbers and
    strings one by one: a DR spec's dict in a third of the time (the worker makes one per
    frame)."""
    if isinstance(obj, _ATOMS):
        return obj
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, list):
        return type(obj)(_plain(v) for v in obj)
    if isinstance(obj, tuple):
        items = [_plain(v) for v in obj]
        return type(obj)(*items) if hasattr(obj, "_fields") else type(obj)(items)
    if isinstance(obj, dict):
        return type(obj)((_plain(k), _plain(v)) for k, v in obj.items())
    return copy.deepcopy(obj)


def static_content_key(spec: SceneSpec, spec_dict: dict | None = None) -> str:
    """A digest (sha256 hex) of what stays put across the views of one scene: every
    object (id, role, source, mesh, primitive shape and size, pose, material with its
    parameters and texture paths) and the support surface (size, height, material).

    Two specs with the same key differ only in parts set per view (camera, lights,
    world, render settings, passes, IR, frame), so an executor may keep the scene it
    built for the first and only move the camera for the second. Numbers are compared
    exactly (JSON of the floats), so any change of a pose, size or parameter — however
    small — gives a new key. ``spec_dict``: ``spec.to_dict()`` when the caller has it
    already (not made again)."""
    d = spec.to_dict() if spec_dict is None else spec_dict
    static = {part: d[part] for part in STATIC_PARTS}
    text = json.dumps(static, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
