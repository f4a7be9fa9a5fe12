"""A poseforge benchmark laid out for a BOP-reading method (SAM-6D, GigaPose, MegaPose),
and BOP19 CSV results back as predictions with the model's size.

:func:`export_bop_method` writes under ``out`` (the method's dataset root)::

    <name>/camera.json, <name>/test_targets_bop19.json
    <name>/<model dir>/obj_XXXXXX.ply + models_info.json   # each dir the method reads
    <name>/test/<scene:06d>/                 # a real folder per scene holding the BOP entries
        rgb/ depth/ mask/ mask_visib/ scene_camera.json scene_gt.json scene_gt_info.json
    <detections file of the method>          # ground-truth detections, CNOS format
    <name>/poseforge_export.json             # where it came from, notes
    HOWTO_<method>.txt                       # the steps to run the method on it

``<name>`` is a BOP dataset name the method's code handles without special cases (the
methods find datasets by name; see each layout module). Entries are relative symlinks
into the poseforge dataset (``copy=True``: copies, for moving to another machine);
``depth/`` comes from the dataset's ``depth_dir`` (``depth`` = the sensor depth,
``depth_gt`` = ground truth). Only the BOP entries are linked: the split folder holds
scene folders only (MegaPose treats every entry as a scene).

Ground-truth detections (CNOS / BOP 2023 default-detections format, one record per GT
instance with a non-empty visible mask)::

    {"scene_id": int, "image_id": int, "category_id": obj_id, "score": 1.0,
     "bbox": [x, y, w, h] (scene_gt_info bbox_visib), "time": 0.0,
     "segmentation": {"counts": [...], "size": [h, w]}}   # uncompressed RLE, column-major
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset
from ..bop.results import read_results_csv
from ..bop.schema import (
    BBOX_VISIB,
    MODELS_INFO_FILE,
    SCENE_CAMERA_FILE,
    SCENE_GT_FILE,
    SCENE_GT_INFO_FILE,
)
from ..bop.targets import TARGETS_FILE, make_targets
from ..errors import InputError, PoseforgeError
from ..evaluation.predictions import Prediction, check_rotation
from ..frames import M_TO_MM
from ..io_utils import atomic_path, read_json, write_json
from . import gigapose, megapose, sam6d
from .bop_layout import BopMethodLayout
from .common import (
    ImportReport,
    mask_to_rle,
    model_size_m,
    place_dir,
    place_file,
    refuse_rgb_in_path,
)

LAYOUTS: dict[str, BopMethodLayout] = {m.LAYOUT.method: m.LAYOUT for m in (sam6d, gigapose, megapose)}
EXPORT_MANIFEST = "poseforge_export.json"
SCENE_DIRS = ("rgb", "gray", "mask", "mask_visib")
SCENE_FILES = (SCENE_CAMERA_FILE, SCENE_GT_FILE, SCENE_GT_INFO_FILE)


def layout(method: str) -> BopMethodLayout:
    try:
        return LAYOUTS[method]
    except KeyError:
        raise PoseforgeError(f"unknown method {method!r} (known: {', '.join(LAYOUTS)})") from None


def gt_detections(ds: BopDataset, mask_dir: str = "mask_visib", scene_ids=None) -> tuple[list[dict], list[str]]:
    """Detections (format above) of every GT instance with a non-empty visible mask, and
    the problems met (an unreadable mask is named and left out)."""
    import cv2

    out: list[dict] = []
    problems: list[str] = []
    for scene_id in ds.scene_ids() if scene_ids is None else scene_ids:
        info_path = ds.scene_dir(scene_id) / SCENE_GT_INFO_FILE
        infos = read_json(info_path) if info_path.is_file() else {}
        for im_id in ds.image_ids(scene_id):
            for g in ds.gt(scene_id, im_id):
                path = ds.scene_dir(scene_id) / mask_dir / f"{im_id:06d}_{g.index:06d}.png"
                mask_u8 = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
                if mask_u8 is None:
                    problems.append(str(InputError("visible mask missing or unreadable", path)))
                    continue
                mask = mask_u8 > 0
                if not mask.any():
                    continue
                bbox = None
                im_infos = infos.get(str(im_id), [])
                if g.index < len(im_infos) and BBOX_VISIB in im_infos[g.index]:
                    bbox = [int(v) for v in im_infos[g.index][BBOX_VISIB]]
                if bbox is None or bbox[2] <= 0:
                    ys, xs = np.nonzero(mask)
                    bbox = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
                out.append({"scene_id": scene_id, "image_id": im_id, "category_id": g.obj_id, "score": 1.0,
                            "bbox": bbox, "time": 0.0, "segmentation": mask_to_rle(mask)})
    return out, problems


def _camera_json(ds: BopDataset) -> dict:
    if ds.camera:
        return dict(ds.camera)
    scene_id = ds.scene_ids()[0]
    im_id = ds.image_ids(scene_id)[0]
    K = ds.camera_K(scene_id, im_id)
    w, h = ds.image_size(scene_id, im_id)
    return {"cx": K[0, 2], "cy": K[1, 2], "fx": K[0, 0], "fy": K[1, 1], "width": w, "height": h,
            "depth_scale": ds.depth_scale(scene_id, im_id)}


def _place_scene(src: Path, dst: Path, depth_dir: str, copy: bool) -> None:
    """The BOP entries of one scene folder (``depth_dir`` as ``depth/``), checked first."""
    if not (src / depth_dir).is_dir():
        raise InputError(f"depth folder {depth_dir!r} not found", src / depth_dir)
    for f in SCENE_FILES[:2]:
        if not (src / f).is_file():
            raise InputError(f"{f} not found", src / f)
    dst.mkdir(parents=True, exist_ok=True)
    for d in SCENE_DIRS:
        if (src / d).is_dir():
            place_dir(src / d, dst / d, copy)
    place_dir(src / depth_dir, dst / "depth", copy)
    for f in SCENE_FILES:
        if (src / f).is_file():
            place_file(src / f, dst / f, copy)


def export_bop_method(ds: BopDataset, out: str | Path, method: str, name: str | None = None, copy: bool = False) -> dict:
    """Lay ``ds`` out for ``method`` under ``out/<name>`` (layout above); returns the
    export manifest (also written as ``<name>/poseforge_export.json``)."""
    lay = layout(method)
    name = name or lay.dataset_names[0]
    if name in lay.refused_names:
        raise PoseforgeError(f"{method}: cannot export as {name!r}: {lay.refused_names[name]}; "
                             f"use one of {', '.join(lay.dataset_names)}")
    if name not in lay.dataset_names:
        raise PoseforgeError(f"{method} finds datasets by name and handles {', '.join(lay.dataset_names)} "
                             f"without special cases; {name!r} is not one of them")
    out = Path(out)
    if method == "sam6d":
        refuse_rgb_in_path(out, "SAM-6D", "its segmentation model finds depth images by replacing 'rgb' in the RGB path")
    root = out / name
    if root.resolve().is_relative_to(ds.root.resolve()) or ds.root.resolve().is_relative_to(root.resolve()):
        raise PoseforgeError(f"the export folder {root} and the dataset {ds.root} must not contain each other")
    notes, problems = [], []  # notes: what the user should know; problems: input left out, named
    # models: every dir the method reads, the same files
    obj_ids = sorted(ds.models_info)
    info = {str(k): v for k, v in sorted(ds.models_info.items())}
    for d in lay.model_dirs:
        for obj_id in obj_ids:
            src = ds.model_path(obj_id)
            if not src.is_file():
                raise InputError(f"model of obj_id {obj_id} not found", src)
            place_file(src, root / d / src.name, copy)
        write_json(root / d / MODELS_INFO_FILE, info)
    if method == "sam6d" and obj_ids != list(range(1, len(obj_ids) + 1)):
        notes.append(f"obj_ids are {obj_ids}, not 1..{len(obj_ids)}: SAM-6D's segmentation model (ISM) numbers objects "
                     "idx + 1; use the ground-truth detections or renumber")
    if lay.fixed_depth_scale:
        found: set[float] = set()
        for s in ds.scene_ids():
            try:
                found.update(ds.depth_scale(s, i) for i in ds.image_ids(s)[:1])
            except InputError:
                continue  # a broken scene is reported below, when it is placed
        scales = sorted(found)
        if any(abs(v - lay.fixed_depth_scale[0]) > 1e-9 for v in scales):
            notes.append(f"depth_scale {scales} mm, not {lay.fixed_depth_scale[0]}: {lay.fixed_depth_scale[1]}")
    # scenes
    split_dir = root / lay.split
    wanted = {f"{s:06d}" for s in ds.scene_ids()}
    if split_dir.is_dir():
        for stale in split_dir.iterdir():  # a re-export of a smaller dataset leaves no extra scenes behind
            if stale.name not in wanted:
                if stale.is_symlink() or stale.is_file():
                    stale.unlink()
                else:
                    shutil.rmtree(stale)
    exported = []
    for scene_id in ds.scene_ids():
        src, dst = ds.scene_dir(scene_id), split_dir / f"{scene_id:06d}"
        try:
            _place_scene(src, dst, ds.depth_dir, copy)
        except InputError as e:  # one broken scene is left out, named, and never stops the others
            problems.append(f"scene {scene_id} not exported: {e}")
            shutil.rmtree(dst, ignore_errors=True)
            continue
        exported.append(scene_id)
    write_json(root / "camera.json", _camera_json(ds))
    targets = ds.targets()
    targets = make_targets(ds, exported) if targets is None else [t for t in targets if int(t["scene_id"]) in exported]
    write_json(root / TARGETS_FILE, targets, indent=None)  # MegaPose asserts every target image exists
    detections_rel = None
    if lay.detections:
        detections_rel = lay.detections.format(name=name, cnos_file=gigapose.CNOS_FILES.get(name, ""))
        dets, det_problems = gt_detections(ds, scene_ids=exported)
        problems += det_problems
        write_json(out / detections_rel, dets, indent=None)
    manifest = {"format": "poseforge.bop-method-export/1", "method": method, "name": name,
                "dataset": str(ds.root.resolve()), "split": ds.split, "depth_dir": ds.depth_dir, "copy": bool(copy),
                "scenes": exported, "detections": detections_rel, "notes": notes, "problems": problems}
    write_json(root / EXPORT_MANIFEST, manifest)
    howto = lay.howto.format(root=str(out.resolve()), name=name,
                             cnos_file=gigapose.CNOS_FILES.get(name, ""))
    if notes:
        howto += "\nNotes:\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    with atomic_path(out / f"HOWTO_{method}.txt") as tmp:
        tmp.write_text(howto, encoding="utf-8")
    return manifest


def import_bop_csv(path: str | Path, ds: BopDataset) -> tuple[list[Prediction], ImportReport]:
    """Predictions of a BOP19 results CSV (``t`` mm → m) with ``size`` = the model's box
    extents (the method was given the model); rows with an unknown ``obj_id`` or a
    rotation that is not one are reported, the rest imported."""
    path = Path(path)
    report = ImportReport()
    preds = []
    for i, e in enumerate(read_results_csv(path)):
        report.n_expected += 1
        where = f"row {i + 1} (scene {e.scene_id} image {e.im_id} obj_id {e.obj_id})"
        try:
            R = check_rotation(e.R, where, path)
            size = model_size_m(ds, e.obj_id)
        except InputError as err:
            report.problems.append(str(err))
            continue
        preds.append(Prediction(e.scene_id, e.im_id, e.obj_id, R, np.asarray(e.t) / M_TO_MM, size=size,
                                score=e.score, time=e.time))
    return preds, report
