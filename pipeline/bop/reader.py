"""Read any BOP scenewise dataset (official ones and poseforge's), lazily and with
errors that name the file.

Layout (BOP)::

    <root>/camera.json                          optional: width, height, depth_scale ...
    <root>/models_eval/ or <root>/models/       models_info.json, obj_XXXXXX.ply (mm)
    <root>/<split>/<scene:06d>/scene_gt.json, scene_camera.json, scene_gt_info.json
    <root>/<split>/<scene:06d>/depth/<im:06d>.png   uint16 × depth_scale = mm
    <root>/<split>/<scene:06d>/scene_objaversepose.json   poseforge sidecar (optional)

``models_eval/`` is preferred when present (BOP evaluates on those models). Poses stay
in BOP units here (R, t mm); :func:`pipeline.core.frames.pose_from_bop` converts to metres.
GT rotations are snapped to the nearest rotation (:func:`pipeline.core.frames.snap_rotation`):
``cam_R_m2c`` is float text, often rounded to 6-8 digits, and scores exactly only once
orthonormal; one that is not a rotation at all is an error naming the file.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.errors import InputError
from ..core.frames import snap_rotation
from ..core.io_utils import read_json
from . import schema
from .schema import SIDECAR_FILE

if TYPE_CHECKING:
    import trimesh

OCCLUSION_LEVELS = (0.0, 0.25, 0.5, 0.75)


@dataclass
class GtInstance:
    """One GT instance of an image: ``R (3, 3)``, ``t (3,)`` mm (model → camera), its index
    in ``scene_gt``, the BOP info (``visib_fract`` ...) and the poseforge sidecar entry."""

    obj_id: int
    R: np.ndarray
    t: np.ndarray
    index: int
    info: dict
    extra: dict

    @property
    def visib_fract(self) -> float:
        return schema.visib_fract(self.info, 1.0)


def _int_keys(data: Any, path: Path) -> dict[int, Any]:
    try:
        return {int(k): v for k, v in data.items()}
    except (ValueError, AttributeError):
        raise InputError("expected an object keyed by integer image ids", path) from None


def occlusion_bin(level: float) -> float:
    """Nearest ObjaversePose occlusion level (0, 0.25, 0.5, 0.75) of a target occlusion."""
    return min(OCCLUSION_LEVELS, key=lambda v: abs(v - float(level)))


class BopDataset:
    """A BOP dataset split. ``root``: dataset folder; ``split``: ``"test"``, ``"val"`` ...
    (default: ``test`` if present, else the only split folder with scenes);
    ``depth_dir``: the depth folder VSD reads (``depth``; poseforge datasets also have
    ``depth_gt``)."""

    def __init__(self, root: str | Path, split: str | None = None, depth_dir: str = "depth"):
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError("dataset folder not found", self.root)
        self.split = split or self._default_split()
        self.split_dir = self.root / self.split
        if not self.split_dir.is_dir():
            raise InputError(f"split {self.split!r} not found", self.split_dir)
        self.depth_dir = depth_dir
        eval_models = self.root / "models_eval"
        self.models_dir = eval_models if (eval_models / schema.MODELS_INFO_FILE).is_file() else self.root / "models"
        self._cache: dict = {}

    def _default_split(self) -> str:
        candidates = sorted(
            p.name for p in self.root.iterdir()
            if p.is_dir() and any((s / schema.SCENE_GT_FILE).is_file() for s in p.iterdir() if s.is_dir())
        )
        if "test" in candidates:
            return "test"
        if len(candidates) == 1:
            return candidates[0]
        raise InputError(
            "cannot choose a split: " + (f"several found ({', '.join(candidates)}); pass --split" if candidates else "no <split>/<scene>/scene_gt.json found"),
            self.root,
        )

    # -- dataset-level files -------------------------------------------------------
    @property
    def camera(self) -> dict:
        """``camera.json`` (``{}`` when absent)."""
        if "camera" not in self._cache:
            p = self.root / schema.CAMERA_FILE
            self._cache["camera"] = read_json(p) if p.is_file() else {}
        return self._cache["camera"]

    @property
    def models_info(self) -> dict[int, dict]:
        """``models_info.json`` keyed by int obj_id (diameters and symmetries in mm)."""
        if "models_info" not in self._cache:
            p = self.models_dir / schema.MODELS_INFO_FILE
            self._cache["models_info"] = _int_keys(read_json(p), p)
        return self._cache["models_info"]

    def model_info(self, obj_id: int) -> dict:
        info = self.models_info.get(int(obj_id))
        if info is None:
            raise InputError(f"no entry for obj_id {obj_id}", self.models_dir / schema.MODELS_INFO_FILE)
        return info

    def model_path(self, obj_id: int) -> Path:
        return self.models_dir / f"obj_{int(obj_id):06d}.ply"

    def model(self, obj_id: int) -> trimesh.Trimesh:
        """The model mesh (trimesh, mm), cached."""
        key = ("model", int(obj_id))
        if key not in self._cache:
            import trimesh

            path = self.model_path(obj_id)
            if not path.is_file():
                raise InputError("model file not found", path)
            try:
                mesh = trimesh.load_mesh(path, process=False)
            except Exception as e:  # trimesh raises many kinds
                raise InputError(f"cannot read PLY: {e}", path) from None
            if len(mesh.vertices) == 0:
                raise InputError("model has no vertices", path)
            self._cache[key] = mesh
        return self._cache[key]

    def model_points(self, obj_id: int) -> np.ndarray:
        """Model vertices ``(n, 3)`` mm (the points BOP's MSSD / MSPD use)."""
        return np.asarray(self.model(obj_id).vertices, dtype=np.float64)

    # -- scenes --------------------------------------------------------------------
    def scene_ids(self) -> list[int]:
        ids = []
        for p in sorted(self.split_dir.iterdir()):
            if p.is_dir() and p.name.isdigit() and (p / schema.SCENE_GT_FILE).is_file():
                ids.append(int(p.name))
        return ids

    def scene_dir(self, scene_id: int) -> Path:
        return self.split_dir / f"{int(scene_id):06d}"

    def scene_json(self, scene_id: int, name: str, required: bool = True) -> dict[int, Any]:
        """One per-scene file (:data:`.schema.SCENE_FILES`) keyed by int image id, cached;
        ``{}`` for a missing file that is not ``required``, else :class:`InputError`."""
        key = (name, int(scene_id))
        if key not in self._cache:
            p = self.scene_dir(scene_id) / name
            if not p.is_file():
                if required:
                    raise InputError("file not found", p)
                self._cache[key] = {}
            else:
                self._cache[key] = _int_keys(read_json(p), p)
        return self._cache[key]

    def image_ids(self, scene_id: int) -> list[int]:
        return sorted(self.scene_json(scene_id, schema.SCENE_GT_FILE))

    def camera_K(self, scene_id: int, im_id: int) -> np.ndarray:
        cam = self.scene_json(scene_id, schema.SCENE_CAMERA_FILE).get(int(im_id))
        path = self.scene_dir(scene_id) / schema.SCENE_CAMERA_FILE
        try:
            return schema.camera_K(cam)
        except (KeyError, TypeError):
            raise InputError(f"no cam_K for image {im_id}", path) from None

    def depth_scale(self, scene_id: int, im_id: int) -> float:
        cam = self.scene_json(scene_id, schema.SCENE_CAMERA_FILE).get(int(im_id), {})
        return float(cam.get(schema.DEPTH_SCALE, self.camera.get(schema.DEPTH_SCALE, 1.0)))

    def image_size(self, scene_id: int, im_id: int) -> tuple:
        """``(width, height)`` from camera.json, else from the depth image."""
        if "width" in self.camera and "height" in self.camera:
            return int(self.camera["width"]), int(self.camera["height"])
        d = self.depth_mm(scene_id, im_id)
        return d.shape[1], d.shape[0]

    def gt(self, scene_id: int, im_id: int) -> list[GtInstance]:
        """GT instances of an image, in ``scene_gt`` order, with info and sidecar entries."""
        scene_dir = self.scene_dir(scene_id)
        entries = self.scene_json(scene_id, schema.SCENE_GT_FILE).get(int(im_id))
        if entries is None:
            raise InputError(f"no image {im_id}", scene_dir / schema.SCENE_GT_FILE)
        infos = self.scene_json(scene_id, schema.SCENE_GT_INFO_FILE, required=False).get(int(im_id), [])
        extras = self.scene_json(scene_id, SIDECAR_FILE, required=False).get(int(im_id), [])
        out = []
        for i, e in enumerate(entries):
            try:
                R, t, obj_id = schema.parse_scene_gt_entry(e)
            except (KeyError, ValueError, TypeError) as err:
                raise InputError(f"image {im_id} instance {i}: bad GT entry ({err})",
                                 scene_dir / schema.SCENE_GT_FILE) from None
            R = snap_rotation(R, f"image {im_id} instance {i} {schema.CAM_R_M2C}", scene_dir / schema.SCENE_GT_FILE)
            out.append(GtInstance(obj_id, R, t, i, infos[i] if i < len(infos) else {}, extras[i] if i < len(extras) else {}))
        return out

    def has_sidecar(self) -> bool:
        ids = self.scene_ids()
        return bool(ids) and (self.scene_dir(ids[0]) / SIDECAR_FILE).is_file()

    def depth_mm(self, scene_id: int, im_id: int) -> np.ndarray:
        """Depth image ``(h, w) float64`` mm (0 = no data): the PNG × ``depth_scale``."""
        import cv2

        folder = self.scene_dir(scene_id) / self.depth_dir
        path = None
        for ext in (".png", ".tif", ".tiff"):
            cand = folder / f"{int(im_id):06d}{ext}"
            if cand.is_file():
                path = cand
                break
        if path is None:
            raise InputError(f"depth image of image {im_id} not found", folder)
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None or img.ndim != 2:
            raise InputError("cannot read as a single-channel depth image", path)
        return img.astype(np.float64) * self.depth_scale(scene_id, im_id)

    def shape_points(self, relpath: str) -> np.ndarray:
        """A sidecar ``shape_points_file`` ``(n, 3)`` metres (relative to the dataset root)."""
        key = ("shape", relpath)
        if key not in self._cache:
            path = self.root / relpath
            if not path.is_file():
                raise InputError("shape points file not found", path)
            try:
                pts = np.load(path)
            except Exception as e:
                raise InputError(f"cannot read .npy: {e}", path) from None
            if pts.ndim != 2 or pts.shape[1] != 3:
                raise InputError(f"expected (n, 3) points, got {pts.shape}", path)
            self._cache[key] = pts.astype(np.float64)
        return self._cache[key]

    def targets(self) -> list[dict[str, Any]] | None:
        """``test_targets_bop19.json`` entries, or ``None`` when the file is absent."""
        p = self.root / schema.TARGETS_FILE
        if not p.is_file():
            return None
        data = read_json(p)
        if not isinstance(data, list):
            raise InputError("expected a list of {scene_id, im_id, obj_id, inst_count}", p)
        return data
