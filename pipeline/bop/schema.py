"""The BOP field schema of poseforge datasets: which files exist, which fields each
entry has, their types and units. The writers (:mod:`.writer`, :mod:`.dr_writer`), the
reader (:mod:`.reader`) and the validator (:mod:`pipeline.datasets.validate`) all use
this module, so a field is named, typed and documented once.

Units follow BOP at the file boundary: poses and model geometry in **mm**, intrinsics
in pixels, ``depth_scale`` in mm per depth-PNG unit; the poseforge sidecar keeps
``size`` in metres and shape points in metres (as the ObjaversePose toolkit does).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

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

    def problem(self, value) -> str | None:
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

    def problems(self, entry) -> list[str]:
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


def is_num(v) -> bool:
    """A finite JSON number (bools excluded)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def is_int(v) -> bool:
    """A JSON integer (bools excluded)."""
    return isinstance(v, int) and not isinstance(v, bool)


# --- entries -----------------------------------------------------------------------------
CAMERA = EntrySchema(CAMERA_FILE, (
    Field("cx", "num", unit="px"), Field("cy", "num", unit="px"),
    Field("fx", "num", unit="px"), Field("fy", "num", unit="px"),
    Field("width", "int", unit="px"), Field("height", "int", unit="px"),
    Field("depth_scale", "num", unit="mm/unit", doc="depth PNG value x depth_scale = mm"),
))
MODEL_INFO = EntrySchema(f"models/{MODELS_INFO_FILE}", (
    Field("diameter", "num", unit="mm"),
    Field("min_x", "num", unit="mm"), Field("min_y", "num", unit="mm"), Field("min_z", "num", unit="mm"),
    Field("size_x", "num", unit="mm"), Field("size_y", "num", unit="mm"), Field("size_z", "num", unit="mm"),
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
    Field("cam_R_m2c", "num", 9, doc="row-major R, model -> camera"),
    Field("cam_t_m2c", "num", 3, unit="mm"),
    Field("obj_id", "int"),
))
SCENE_CAMERA = EntrySchema(f"<split>/<scene:06d>/{SCENE_CAMERA_FILE}", (
    Field("cam_K", "num", 9, unit="px", doc="row-major K"),
    Field("depth_scale", "num", unit="mm/unit"),
    Field("cam_R_w2c", "num", 9, doc="row-major R, world -> camera"),
    Field("cam_t_w2c", "num", 3, unit="mm"),
))
SCENE_GT_INFO = EntrySchema(f"<split>/<scene:06d>/{SCENE_GT_INFO_FILE}", (
    Field("bbox_obj", "int", 4, unit="px", doc="x, y, w, h of the uncut silhouette"),
    Field("bbox_visib", "int", 4, unit="px", doc="x, y, w, h of the visible mask"),
    Field("px_count_all", "int", unit="px"),
    Field("px_count_valid", "int", unit="px"),
    Field("px_count_visib", "int", unit="px"),
    Field("visib_fract", "num", doc="px_count_visib / px_count_all"),
))
SIDECAR = EntrySchema(f"<split>/<scene:06d>/{SIDECAR_FILE}", (
    Field("obj_id", "int"),
    Field("catalog_id", "str"),
    Field("category", "str?"),
    Field("symmetry", "str", doc="a pipeline.symmetry label"),
    Field("size", "num", 3, unit="m", doc="canonical bounding-box extents"),
    Field("occlusion_level", "num", doc="planned occlusion level (ObjaversePose bins)"),
    Field("visib_fract_measured", "num", doc="= scene_gt_info visib_fract"),
    Field("shape_points_file", "str", doc="(2048, 3) float32 .npy, metres, relative to the dataset root"),
    Field("base_obj_id", "int", required=False, doc="DR sets: the model a variant derives from"),
    Field("variant", "int", required=False),
    Field("variant_kind", "str?", required=False, doc="None for the original model"),
))
TARGET = EntrySchema(TARGETS_FILE, (
    Field("scene_id", "int"), Field("im_id", "int"), Field("obj_id", "int"), Field("inst_count", "int"),
))
DATASET = EntrySchema(DATASET_FILE, (
    Field("protocol", "str"),
))
#: Top-level keys of ``dataset.json`` beyond :data:`DATASET` whose type varies by protocol.
DATASET_KEYS = ("parameters", "seed", "versions", "software")


# --- builders and parsers (one spelling of the fields) -----------------------------------
def camera_entry(K, width: int, height: int, depth_scale_mm: float) -> dict:
    """``camera.json``: ``K (3, 3)`` px, image size px, ``depth_scale`` mm/unit."""
    K = np.asarray(K, dtype=np.float64)
    return {"cx": float(K[0, 2]), "cy": float(K[1, 2]), "fx": float(K[0, 0]), "fy": float(K[1, 1]),
            "width": int(width), "height": int(height), "depth_scale": float(depth_scale_mm)}


def scene_camera_entry(K, depth_scale_mm: float, R_w2c, t_w2c_mm) -> dict:
    """One image of ``scene_camera.json``: ``K (3, 3)`` px, ``depth_scale`` mm/unit,
    ``R_w2c (3, 3)``, ``t_w2c_mm (3,)`` mm (world → camera)."""
    return {
        "cam_K": [float(v) for v in np.asarray(K).reshape(-1)],
        "depth_scale": float(depth_scale_mm),
        "cam_R_w2c": [float(v) for v in np.asarray(R_w2c).reshape(-1)],
        "cam_t_w2c": [float(v) for v in np.asarray(t_w2c_mm).reshape(-1)],
    }


def sidecar_entry(obj_id: int, catalog_id: str | None, category: str | None, symmetry: str, size_m,
                  occlusion_level: float, visib_fract_measured: float, shape_points_file: str) -> dict:
    """One GT instance of ``scene_objaversepose.json`` (:data:`SIDECAR`'s required fields,
    in order): ``size_m (3,)`` canonical extents in metres; ``shape_points_file``
    relative to the dataset root."""
    return {"obj_id": int(obj_id), "catalog_id": catalog_id, "category": category, "symmetry": symmetry,
            "size": [float(v) for v in size_m], "occlusion_level": float(occlusion_level),
            "visib_fract_measured": float(visib_fract_measured), "shape_points_file": shape_points_file}


def parse_scene_gt_entry(entry) -> tuple:
    """``(R (3, 3) float64, t (3,) float64 mm, obj_id int)`` of one ``scene_gt`` entry
    (model → camera); ``KeyError`` / ``ValueError`` / ``TypeError`` on a bad entry."""
    R = np.asarray(entry["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
    t = np.asarray(entry["cam_t_m2c"], dtype=np.float64).reshape(3)
    return R, t, int(entry["obj_id"])


def camera_K(entry) -> np.ndarray:
    """``K (3, 3) float64`` px of a ``scene_camera`` entry (``KeyError`` without ``cam_K``)."""
    return np.asarray(entry["cam_K"], dtype=np.float64).reshape(3, 3)
