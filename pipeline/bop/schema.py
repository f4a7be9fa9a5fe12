"""The BOP field schema of poseforge datasets: which files exist, which fields each
entry has, their types and units. The writers (:mod:`.writer`, :mod:`.dr_writer`), the
reader (:mod:`.reader`) and the validator (:mod:`.validate`) all use
this module, so a field is named, typed and documented once.

Units follow BOP at the file boundary: poses and model geometry in **mm**, intrinsics
in pixels, ``depth_scale`` in mm per depth-PNG unit; the poseforge sidecar keeps
``size`` in metres and shape points in metres (as the ObjaversePose toolkit does).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

# --- files -------------------------------------------------------------------------------
CAMERA_FILE = "camera.json"
DATASET_FILE = "dataset.json"
MODELS_INFO_FILE = "models_info.json"              # in models/ (or models_eval/)
TARGETS_FILE = "test_targets_bop19.json"
SCENE_GT_FILE = "scene_gt.json"                    # in <split>/<scene:06d>/
SCENE_CAMERA_FILE = "scene_camera.json"
SCENE_GT_INFO_FILE = "scene_gt_info.json"
SIDECAR_FILE = "scene_objaversepose.json"          # poseforge's per-instance extras
#: The per-scene JSON files, keyed by image id, one entry (a list for GT) per image.
SCENE_FILES = (SCENE_GT_FILE, SCENE_CAMERA_FILE, SCENE_GT_INFO_FILE, SIDECAR_FILE)

#: Field kinds: a finite number, an integer (not bool), a string, a string or null.
KINDS = ("num", "int", "str", "str?")


@dataclass(frozen=True)
class Field:
    """One JSON field. ``kind``: one of :data:`KINDS`; ``length``: a list of that many
    values of ``kind`` (``None``: a scalar); ``unit``: ``"mm"``, ``"px"``, ``"m"``,
    ``"mm/unit"`` or ``""``; ``required``: a writer always writes it."""

    name: str
    kind: str
    length: int | None = None
    unit: str = ""
    doc: str = ""
    required: bool = True

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not of this field's type (``None`` when it is)."""
        if self.length is not None:
            test = is_int if self.kind == "int" else is_num
            if not (isinstance(value, list) and len(value) == self.length and all(test(x) for x in value)):
                return f"{self.name} must be a list of {self.length} {self.kind}s"
            return None
        ok = {"num": is_num, "int": is_int, "str": lambda v: isinstance(v, str),
              "str?": lambda v: v is None or isinstance(v, str)}[self.kind](value)
        return None if ok else f"{self.name} must be {self.kind}, got {value!r}"[:200]


@dataclass(frozen=True)
class EntrySchema:
    """The fields of one JSON object kind, in the order writers write them; ``file``:
    where such objects live (relative to the dataset root)."""

    file: str
    fields: tuple[Field, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    @property
    def required_names(self) -> tuple[str, ...]:
        """The fields a writer always writes, in order."""
        return tuple(f.name for f in self.fields if f.required)

    @property
    def optional_names(self) -> tuple[str, ...]:
        """The fields only some writers write, in order."""
        return tuple(f.name for f in self.fields if not f.required)

    def entry(self, *values: Any) -> dict[str, Any]:
        """The JSON object of :attr:`required_names` ``= values`` (in this order): how
        every builder below names its fields, so the names are spelled once."""
        return dict(zip(self.required_names, values, strict=True))

    def problems(self, entry: Any) -> list[str]:
        """Every missing or mistyped required field of ``entry`` (a parsed JSON value),
        one line each; ``[]`` when the entry is complete and typed right."""
        if not isinstance(entry, Mapping):
            return [f"expected an object, got {type(entry).__name__}"]
        out = []
        for f in self.fields:
            if f.name not in entry:
                if f.required:
                    out.append(f"missing field {f.name!r}")
                continue
            p = f.problem(entry[f.name])
            if p:
                out.append(p)
        return out


def is_num(v: Any) -> bool:
    """A finite JSON number (bools excluded)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def is_int(v: Any) -> bool:
    """A JSON integer (bools excluded)."""
    return isinstance(v, int) and not isinstance(v, bool)


# --- entries -----------------------------------------------------------------------------
#: Field names code reads one by one (the rest are read through the typed records below).
CAM_K, CAM_R_M2C, CAM_T_M2C = "cam_K", "cam_R_m2c", "cam_t_m2c"
CAM_R_W2C, CAM_T_W2C = "cam_R_w2c", "cam_t_w2c"
DEPTH_SCALE, OBJ_ID, VISIB_FRACT, PX_COUNT_VISIB = "depth_scale", "obj_id", "visib_fract", "px_count_visib"
BBOX_VISIB = "bbox_visib"
#: ``models_info`` extents (mm) along the model's x, y, z.
MODEL_SIZE_FIELDS = ("size_x", "size_y", "size_z")

CAMERA = EntrySchema(CAMERA_FILE, (
    Field("cx", "num", unit="px"), Field("cy", "num", unit="px"),
    Field("fx", "num", unit="px"), Field("fy", "num", unit="px"),
    Field("width", "int", unit="px"), Field("height", "int", unit="px"),
    Field(DEPTH_SCALE, "num", unit="mm/unit", doc="depth PNG value x depth_scale = mm"),
))
MODEL_INFO = EntrySchema(f"models/{MODELS_INFO_FILE}", (
    Field("diameter", "num", unit="mm"),
    Field("min_x", "num", unit="mm"), Field("min_y", "num", unit="mm"), Field("min_z", "num", unit="mm"),
    *(Field(name, "num", unit="mm") for name in MODEL_SIZE_FIELDS),
))
#: Optional ``models_info`` lists: ``symmetries_discrete`` entries are row-major 4x4
#: transforms (:data:`SYMMETRY_DISCRETE_LENGTH` numbers, translation mm),
#: ``symmetries_continuous`` entries are :data:`CONTINUOUS_SYMMETRY` objects.
SYMMETRIES_DISCRETE, SYMMETRIES_CONTINUOUS = "symmetries_discrete", "symmetries_continuous"
SYMMETRY_DISCRETE_LENGTH = 16
CONTINUOUS_SYMMETRY = EntrySchema(f"models/{MODELS_INFO_FILE}", (
    Field("axis", "num", 3), Field("offset", "num", 3, unit="mm"),
))
SCENE_GT = EntrySchema(f"<split>/<scene:06d>/{SCENE_GT_FILE}", (
    Field(CAM_R_M2C, "num", 9, doc="row-major R, model -> camera"),
    Field(CAM_T_M2C, "num", 3, unit="mm"),
    Field(OBJ_ID, "int"),
))
SCENE_CAMERA = EntrySchema(f"<split>/<scene:06d>/{SCENE_CAMERA_FILE}", (
    Field(CAM_K, "num", 9, unit="px", doc="row-major K"),
    Field(DEPTH_SCALE, "num", unit="mm/unit"),
    Field(CAM_R_W2C, "num", 9, doc="row-major R, world -> camera"),
    Field(CAM_T_W2C, "num", 3, unit="mm"),
))
SCENE_GT_INFO = EntrySchema(f"<split>/<scene:06d>/{SCENE_GT_INFO_FILE}", (
    Field("bbox_obj", "int", 4, unit="px", doc="x, y, w, h of the uncut silhouette"),
    Field(BBOX_VISIB, "int", 4, unit="px", doc="x, y, w, h of the visible mask"),
    Field("px_count_all", "int", unit="px"),
    Field("px_count_valid", "int", unit="px"),
    Field(PX_COUNT_VISIB, "int", unit="px"),
    Field(VISIB_FRACT, "num", doc="px_count_visib / px_count_all"),
))
SIDECAR = EntrySchema(f"<split>/<scene:06d>/{SIDECAR_FILE}", (
    Field(OBJ_ID, "int"),
    Field("catalog_id", "str"),
    Field("category", "str?"),
    Field("symmetry", "str", doc="a pipeline.core.symmetry label"),
    Field("size", "num", 3, unit="m", doc="canonical bounding-box extents"),
    Field("occlusion_level", "num", doc="planned occlusion level (ObjaversePose bins)"),
    Field("visib_fract_measured", "num", doc="= scene_gt_info visib_fract"),
    Field("shape_points_file", "str", doc="(2048, 3) float32 .npy, metres, relative to the dataset root"),
    Field("base_obj_id", "int", required=False, doc="DR sets: the model a variant derives from"),
    Field("variant", "int", required=False),
    Field("variant_kind", "str?", required=False, doc="None for the original model"),
))
TARGET = EntrySchema(TARGETS_FILE, (
    Field("scene_id", "int"), Field("im_id", "int"), Field(OBJ_ID, "int"), Field("inst_count", "int"),
))
DATASET = EntrySchema(DATASET_FILE, (
    Field("protocol", "str"),
))
#: Top-level keys of ``dataset.json`` beyond :data:`DATASET` whose type varies by protocol.
DATASET_KEYS = ("parameters", "seed", "versions", "software")
#: Keys of ``dataset.json`` that record the machine a set was made on (library versions,
#: platform string, render devices), not its data: two sets with the same data may differ here.
DATASET_ENVIRONMENT_KEYS = ("software", "render_device")


def dataset_data_fields(dataset: dict[str, Any]) -> dict[str, Any]:
    """``dataset.json`` without :data:`DATASET_ENVIRONMENT_KEYS`: what must be equal for two
    renders of the same data on different machines."""
    return {k: v for k, v in dataset.items() if k not in DATASET_ENVIRONMENT_KEYS}


# --- builders and parsers (one spelling of the fields) -----------------------------------
def _floats(values: Any) -> list[float]:
    return [float(v) for v in np.asarray(values).reshape(-1)]


def camera_entry(K: Any, width: int, height: int, depth_scale_mm: float) -> dict[str, Any]:
    """``camera.json``: ``K (3, 3)`` px, image size px, ``depth_scale`` mm/unit."""
    K = np.asarray(K, dtype=np.float64)
    return CAMERA.entry(float(K[0, 2]), float(K[1, 2]), float(K[0, 0]), float(K[1, 1]),
                        int(width), int(height), float(depth_scale_mm))


def scene_camera_entry(K: Any, depth_scale_mm: float, R_w2c: Any, t_w2c_mm: Any) -> dict[str, Any]:
    """One image of ``scene_camera.json``: ``K (3, 3)`` px, ``depth_scale`` mm/unit,
    ``R_w2c (3, 3)``, ``t_w2c_mm (3,)`` mm (world → camera)."""
    return SCENE_CAMERA.entry(_floats(K), float(depth_scale_mm), _floats(R_w2c), _floats(t_w2c_mm))


def scene_gt_entry(R_m2c: Any, t_m2c_mm: Any, obj_id: int) -> dict[str, Any]:
    """One GT instance of ``scene_gt.json``: ``R_m2c (3, 3)`` (or its 9 row-major
    values), ``t_m2c_mm (3,)`` mm, model → camera (:func:`pipeline.core.frames.pose_to_bop`
    converts from metres)."""
    return SCENE_GT.entry(_floats(R_m2c), _floats(t_m2c_mm), int(obj_id))


def gt_info_entry(bbox_obj: Sequence[int], bbox_visib: Sequence[int], px_count_all: int, px_count_valid: int,
                  px_count_visib: int, visib_fract: float) -> dict[str, Any]:
    """One GT instance of ``scene_gt_info.json``: boxes ``[x, y, w, h]`` px
    (``[-1, -1, -1, -1]`` when empty), pixel counts, ``visib_fract`` in [0, 1]."""
    return SCENE_GT_INFO.entry([int(v) for v in bbox_obj], [int(v) for v in bbox_visib], int(px_count_all),
                               int(px_count_valid), int(px_count_visib), float(visib_fract))


def sidecar_entry(obj_id: int, catalog_id: str | None, category: str | None, symmetry: str, size_m: Any,
                  occlusion_level: float, visib_fract_measured: float, shape_points_file: str) -> dict[str, Any]:
    """One GT instance of ``scene_objaversepose.json`` (:data:`SIDECAR`'s required fields,
    in order): ``size_m (3,)`` canonical extents in metres; ``shape_points_file``
    relative to the dataset root."""
    return SIDECAR.entry(int(obj_id), catalog_id, category, symmetry, [float(v) for v in size_m],
                         float(occlusion_level), float(visib_fract_measured), shape_points_file)


def sidecar_variant_fields(base_obj_id: int, variant: int, variant_kind: str | None) -> dict[str, Any]:
    """The optional :data:`SIDECAR` fields a DR set adds to a target's entry: the model
    it derives from, its variant index (0 = the original) and kind (``None``: original)."""
    return dict(zip(SIDECAR.optional_names, (int(base_obj_id), int(variant), variant_kind), strict=True))


def target_entry(scene_id: int, im_id: int, obj_id: int, inst_count: int) -> dict[str, Any]:
    """One entry of ``test_targets_bop19.json``: ``inst_count`` instances of ``obj_id``
    in image ``im_id`` of scene ``scene_id`` are BOP19 targets."""
    return TARGET.entry(int(scene_id), int(im_id), int(obj_id), int(inst_count))


@dataclass(frozen=True)
class GtInfo:
    """One ``scene_gt_info`` entry, read (fields as :data:`SCENE_GT_INFO`): boxes
    ``[x, y, w, h]`` px, pixel counts px, ``visib_fract`` unitless."""

    bbox_obj: list[int]
    bbox_visib: list[int]
    px_count_all: int
    px_count_valid: int
    px_count_visib: int
    visib_fract: float

    @classmethod
    def from_entry(cls, entry: Mapping[str, Any]) -> GtInfo:
        """``KeyError`` on a missing field (check with :meth:`EntrySchema.problems` first)."""
        return cls(*(entry[n] for n in SCENE_GT_INFO.names))

    def to_entry(self) -> dict[str, Any]:
        return gt_info_entry(self.bbox_obj, self.bbox_visib, self.px_count_all, self.px_count_valid,
                             self.px_count_visib, self.visib_fract)


@dataclass(frozen=True)
class SidecarInstance:
    """The required fields of one sidecar entry, read (as :data:`SIDECAR`): ``size``
    (3,) m, ``shape_points_file`` relative to the dataset root."""

    obj_id: int
    catalog_id: str
    category: str | None
    symmetry: str
    size: list[float]
    occlusion_level: float
    visib_fract_measured: float
    shape_points_file: str

    @classmethod
    def from_entry(cls, entry: Mapping[str, Any]) -> SidecarInstance:
        """``KeyError`` on a missing field (check with :meth:`EntrySchema.problems` first)."""
        return cls(*(entry[n] for n in SIDECAR.required_names))


@dataclass(frozen=True)
class Target:
    """One ``test_targets_bop19.json`` entry (hashable: a set of targets compares files)."""

    scene_id: int
    im_id: int
    obj_id: int
    inst_count: int

    @classmethod
    def from_entry(cls, entry: Mapping[str, Any]) -> Target:
        """``KeyError`` on a missing field (check with :meth:`EntrySchema.problems` first)."""
        return cls(*(entry[n] for n in TARGET.names))

    def to_entry(self) -> dict[str, Any]:
        return target_entry(self.scene_id, self.im_id, self.obj_id, self.inst_count)


def parse_scene_gt_entry(entry: Any) -> tuple[np.ndarray, np.ndarray, int]:
    """``(R (3, 3) float64, t (3,) float64 mm, obj_id int)`` of one ``scene_gt`` entry
    (model → camera); ``KeyError`` / ``ValueError`` / ``TypeError`` on a bad entry."""
    R = np.asarray(entry[CAM_R_M2C], dtype=np.float64).reshape(3, 3)
    t = np.asarray(entry[CAM_T_M2C], dtype=np.float64).reshape(3)
    return R, t, int(entry[OBJ_ID])


def camera_K(entry: Any) -> np.ndarray:
    """``K (3, 3) float64`` px of a ``scene_camera`` entry (``KeyError`` without ``cam_K``)."""
    return np.asarray(entry[CAM_K], dtype=np.float64).reshape(3, 3)


def visib_fract(info: Mapping[str, Any], default: float) -> float:
    """``visib_fract`` of a ``scene_gt_info`` entry (``default`` when it has none: BOP
    datasets without ``scene_gt_info``)."""
    return float(info.get(VISIB_FRACT, default))
