"""Pieces every bridge shares: COCO run-length masks, file placement, GT look-ups.

Masks in CNOS / SAM-6D / GigaPose detection files are COCO *uncompressed* RLE:
``{"counts": [n0, n1, ...], "size": [h, w]}`` — run lengths over the mask flattened in
column-major (Fortran) order, starting with a run of zeros (``n0`` may be 0).
"""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset
from ..bop.schema import MODELS_INFO_FILE
from ..core.errors import InputError
from ..core.frames import M_TO_MM, similarity_scale
from ..core.io_utils import atomic_path


@dataclass
class ImportReport:
    """What an importer found: ``n_expected`` answers looked for, ``missing`` (the method
    gave no answer: scored as failures) and ``problems`` (unreadable or invalid entries,
    each message naming its file); the valid rest is imported."""

    n_expected: int = 0
    missing: list = field(default_factory=list)
    problems: list = field(default_factory=list)


def mask_to_rle(mask: np.ndarray) -> dict:
    """``(h, w)`` bool mask → COCO uncompressed RLE ``{"counts": [int], "size": [h, w]}``."""
    mask = np.asarray(mask, dtype=bool)
    flat = mask.ravel(order="F")
    if flat.size == 0:
        return {"counts": [], "size": [int(mask.shape[0]), int(mask.shape[1])]}
    bounds = np.concatenate([[0], np.flatnonzero(flat[1:] != flat[:-1]) + 1, [flat.size]])
    runs = np.diff(bounds)
    if flat[0]:
        runs = np.concatenate([[0], runs])  # RLE always starts with a run of zeros
    return {"counts": [int(c) for c in runs], "size": [int(mask.shape[0]), int(mask.shape[1])]}


def rle_to_mask(rle: dict, where: str = "segmentation", path: str | Path | None = None) -> np.ndarray:
    """COCO uncompressed RLE → ``(h, w)`` bool mask; malformed input is an :class:`InputError`."""
    try:
        h, w = (int(v) for v in rle["size"])
        counts = np.asarray(rle["counts"], dtype=np.int64)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where}: expected uncompressed RLE {{counts: [int], size: [h, w]}}", path) from None
    if counts.ndim != 1 or np.any(counts < 0) or int(counts.sum()) != h * w:
        raise InputError(f"{where}: RLE counts do not add up to {h}x{w} pixels", path)
    values = np.arange(len(counts)) % 2 == 1
    return np.repeat(values, counts).reshape((h, w), order="F")


def place_file(src: Path, dst: Path, copy: bool) -> None:
    """``dst`` becomes a copy of ``src`` (atomically) or a relative symlink to it."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if copy:
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
        return
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    dst.symlink_to(os.path.relpath(src.resolve(), dst.parent.resolve()))


def place_dir(src: Path, dst: Path, copy: bool) -> None:
    """``dst`` becomes a copy of the folder ``src`` or a relative symlink to it."""
    if dst.is_symlink():
        dst.unlink()
    elif dst.exists():
        shutil.rmtree(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    if copy:
        shutil.copytree(src, dst, symlinks=False)
    else:
        dst.symlink_to(os.path.relpath(src.resolve(), dst.parent.resolve()))


def rgb_path(ds: BopDataset, scene_id: int, im_id: int) -> Path:
    """The RGB image of an image (``rgb/<im:06d>.png``, ``.jpg`` or ``.jpeg``)."""
    folder = ds.scene_dir(scene_id) / "rgb"
    for ext in (".png", ".jpg", ".jpeg"):
        p = folder / f"{im_id:06d}{ext}"
        if p.is_file():
            return p
    raise InputError(f"RGB image of image {im_id} not found", folder)


def write_rgb_png(ds: BopDataset, scene_id: int, im_id: int, dst: Path) -> None:
    """``dst`` (PNG) = the image's RGB: the file copied when it is a PNG, re-encoded otherwise."""
    src = rgb_path(ds, scene_id, im_id)
    if src.suffix == ".png":
        place_file(src, dst, copy=True)
        return
    import cv2

    img = cv2.imread(str(src), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError("cannot read image", src)
    with atomic_path(dst) as tmp:
        if not cv2.imwrite(str(tmp), img):  # the temporary name keeps the .png suffix
            raise InputError("cannot write PNG", dst)


def refuse_rgb_in_path(path: Path, method: str, why: str) -> None:
    """Raise when ``path`` contains ``rgb`` in a folder name: ``why`` names the reader that
    finds sibling folders by replacing every ``rgb`` in the image path."""
    parts = [p for p in Path(os.path.abspath(path)).parts if "rgb" in p.lower()]
    if parts:
        raise InputError(f"{method} export: the output path must not contain 'rgb' (found in {parts[0]!r}): {why}", path)


def model_size_m(ds: BopDataset, obj_id: int) -> np.ndarray:
    """``(3,)`` m: the model's box extents from ``models_info`` (``size_x/y/z`` mm)."""
    info = ds.model_info(obj_id)
    try:
        return np.array([info["size_x"], info["size_y"], info["size_z"]], dtype=np.float64) / M_TO_MM
    except KeyError:
        raise InputError(f"obj_id {obj_id}: models_info has no size_x/size_y/size_z", ds.models_dir / MODELS_INFO_FILE) from None


def pose_in_canonical(T_cam_mesh: np.ndarray, T_canonical_to_mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A method's pose of its mesh → poseforge's ``R (3, 3)``, ``t (3,)`` m of the canonical frame.

    ``T_cam_mesh (4, 4)``: ``x_cam = T_cam_mesh x_mesh`` (metres); ``T_canonical_to_mesh
    (4, 4)`` similarity: ``x_mesh = T_canonical_to_mesh x_canonical`` (mesh units per metre
    as its scale). Then ``x_cam = (T_cam_mesh T_canonical_to_mesh) x_canonical`` and the
    uniform scale is divided out of the rotation block.
    """
    T = np.asarray(T_cam_mesh, dtype=np.float64) @ np.asarray(T_canonical_to_mesh, dtype=np.float64)
    s = similarity_scale(T)
    return T[:3, :3] / s, T[:3, 3].copy()


def nearest_gt(ds: BopDataset, scene_id: int, im_id: int, t_m: np.ndarray, obj_ids=None):
    """``(GtInstance, distance m)`` of the image's GT instance whose translation is nearest
    ``t_m (3,)`` (among ``obj_ids`` when given); ``(None, inf)`` when there is none."""
    best, best_d = None, np.inf
    for g in ds.gt(scene_id, im_id):
        if obj_ids is not None and g.obj_id not in obj_ids:
            continue
        d = float(np.linalg.norm(g.t / M_TO_MM - np.asarray(t_m, dtype=np.float64)))
        if d < best_d:
            best, best_d = g, d
    return best, best_d
