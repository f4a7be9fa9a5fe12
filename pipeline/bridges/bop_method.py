"""A poseforge benchmark laid out for a BOP-reading method (SAM-6D, GigaPose, MegaPose),
and BOP19 CSV results back as predictions with the model's size.

:func:`export_bop_method` writes under ``out`` (the method's dataset root)::

    <name>/camera.json, <name>/test_targets_bop19.json
    <name>/<model dir>/obj_XXXXXX.ply + models_info.json   # each dir the method reads
    <name>/test/<scene:06d>/                 # a real folder per scene holding the BOP entries
        rgb/ depth/ mask/ mask_visib/ scene_camera.json scene_gt.json scene_gt_info.json
    <detections files of the method>         # ground-truth detections, CNOS format
    <name>/poseforge_export.json             # where it came from, what was left out, notes
    HOWTO_<method>.txt                       # the steps to run the method on it

``<name>`` is a BOP dataset name the method's code handles without special cases (the
methods find datasets by name; see each layout module, which names the upstream commit
its facts were read at). Entries are relative symlinks into the poseforge dataset
(``copy=True``: copies, for moving to another machine); ``depth/`` comes from the
dataset's ``depth_dir`` (``depth`` = the sensor depth, ``depth_gt`` = ground truth).
Only the BOP entries are linked: the split folder holds scene folders only (MegaPose
treats every entry as a scene). Where the method stops on a split image without a BOP19
target or a detection (GigaPose), the scene files are written as copies listing only
the images with both.

Ground-truth detections (CNOS / BOP 2023 default-detections format, one record per GT
instance with a non-empty visible mask that the method's loader keeps)::

    {"scene_id": int, "image_id": int, "category_id": obj_id, "score": 1.0,
     "bbox": [x, y, w, h] (scene_gt_info bbox_visib), "time": 0.0,
     "segmentation": {"counts": [...], "size": [h, w]}}   # uncompressed RLE, column-major

What is not exported is named in the manifest: ``skipped`` (``{scene_id, im_id, inst,
obj_id, reason}``; ``inst`` and ``obj_id`` absent for a whole image): what the method
would drop or stop on, scored as failures; ``problems``: input that could not be read.
"""
from __future__ import annotations

import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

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
from ..core.errors import InputError, PoseforgeError
from ..core.frames import M_TO_MM
from ..core.io_utils import atomic_path, read_json, write_json
from ..evaluation.predictions import Prediction
from . import gigapose, megapose, sam6d
from .bop_layout import BopMethodLayout, DetectionCheck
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
EXPORT_FORMAT = "poseforge.bop-method-export/2"
SCENE_DIRS = ("rgb", "gray", "mask", "mask_visib")
SCENE_FILES = (SCENE_CAMERA_FILE, SCENE_GT_FILE, SCENE_GT_INFO_FILE)


def layout(method: str) -> BopMethodLayout:
    try:
        return LAYOUTS[method]
    except KeyError:
        raise PoseforgeError(f"unknown method {method!r} (known: {', '.join(LAYOUTS)})") from None


@dataclass
class DetectionSet:
    """Ground-truth detections of a dataset: ``detections`` (format above), ``skipped``
    (instances left out, ``{scene_id, im_id, inst, obj_id, reason}``) and ``problems``
    (unreadable input, each naming its file)."""

    detections: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[dict[str, Any]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _bbox_of(mask: np.ndarray, info: dict) -> list[int]:
    """``[x, y, w, h]``: the instance's ``bbox_visib``, or the mask's box when it has none."""
    if BBOX_VISIB in info and int(info[BBOX_VISIB][2]) > 0:
        return [int(v) for v in info[BBOX_VISIB]]
    ys, xs = np.nonzero(mask)
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]


def gt_detections(ds: BopDataset, mask_dir: str = "mask_visib", scene_ids=None,
                  check: DetectionCheck | None = None) -> DetectionSet:
    """A detection (format above) per GT instance with a non-empty visible mask that
    ``check`` (a method's loader filter, :data:`~.bop_layout.DetectionCheck`, given the
    dataset's ``depth_dir`` depth in metres) keeps; the others are ``skipped`` with the
    reason, unreadable masks or depth ``problems``."""
    import cv2

    found = DetectionSet()
    for scene_id in ds.scene_ids() if scene_ids is None else scene_ids:
        for im_id in ds.image_ids(scene_id):
            depth_m = None
            for g in ds.gt(scene_id, im_id):
                where = {"scene_id": scene_id, "im_id": im_id, "inst": g.index, "obj_id": g.obj_id}
                path = ds.scene_dir(scene_id) / mask_dir / f"{im_id:06d}_{g.index:06d}.png"
                mask_u8 = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
                if mask_u8 is None:
                    found.problems.append(str(InputError("visible mask missing or unreadable", path)))
                    continue
                mask = mask_u8 > 0
                if not mask.any():
                    found.skipped.append({**where, "reason": f"empty {mask_dir} mask"})
                    continue
                if check is not None:
                    try:
                        if depth_m is None:
                            depth_m = ds.depth_mm(scene_id, im_id) / M_TO_MM
                        K = ds.camera_K(scene_id, im_id)
                        diameter_m = float(ds.model_info(g.obj_id)["diameter"]) / M_TO_MM
                    except KeyError:
                        found.problems.append(str(InputError(f"obj_id {g.obj_id}: models_info has no diameter",
                                                             ds.models_dir / MODELS_INFO_FILE)))
                        continue
                    except InputError as e:  # the image's depth or camera: none of its instances can be checked
                        found.problems.append(f"scene {scene_id} image {im_id} not exported: {e}")
                        break
                    reason = check(mask, depth_m, K, diameter_m)
                    if reason is not None:
                        found.skipped.append({**where, "reason": reason})
                        continue
                found.detections.append({"scene_id": scene_id, "image_id": im_id, "category_id": g.obj_id,
                                         "score": 1.0, "bbox": _bbox_of(mask, g.info), "time": 0.0,
                                         "segmentation": mask_to_rle(mask)})
    return found


def _camera_json(ds: BopDataset) -> dict:
    if ds.camera:
        return dict(ds.camera)
    scene_id = ds.scene_ids()[0]
    im_id = ds.image_ids(scene_id)[0]
    K = ds.camera_K(scene_id, im_id)
    w, h = ds.image_size(scene_id, im_id)
    return {"cx": K[0, 2], "cy": K[1, 2], "fx": K[0, 0], "fy": K[1, 1], "width": w, "height": h,
            "depth_scale": ds.depth_scale(scene_id, im_id)}


def _check_scene(src: Path, depth_dir: str) -> None:
    """:class:`InputError` when a scene folder lacks what every method reads."""
    if not (src / depth_dir).is_dir():
        raise InputError(f"depth folder {depth_dir!r} not found", src / depth_dir)
    for f in SCENE_FILES[:2]:
        if not (src / f).is_file():
            raise InputError(f"{f} not found", src / f)


def _place_scene(src: Path, dst: Path, depth_dir: str, copy: bool, images: set[int] | None = None) -> None:
    """The BOP entries of one (checked) scene folder, ``depth_dir`` as ``depth/``; with
    ``images``, the scene files are written as copies listing only those image ids."""
    dst.mkdir(parents=True, exist_ok=True)
    for d in SCENE_DIRS:
        if (src / d).is_dir():
            place_dir(src / d, dst / d, copy)
    place_dir(src / depth_dir, dst / "depth", copy)
    for f in SCENE_FILES:
        if not (src / f).is_file():
            continue
        if images is None:
            place_file(src / f, dst / f, copy)
        else:  # replaces a link of an earlier export, never writes through it
            write_json(dst / f, {k: v for k, v in read_json(src / f).items() if int(k) in images})


def _images_with_target_and_detection(ds: BopDataset, scene_ids: list[int], targets: list[dict],
                                      detections: list[dict]) -> tuple[dict[int, set[int]], list[dict]]:
    """``{scene_id: image ids}`` of the images (keys of ``scene_camera.json``) that have a
    target and a detection, and a ``skipped`` entry for every other one."""
    with_target = {(int(t["scene_id"]), int(t["im_id"])) for t in targets}
    with_detection = {(int(d["scene_id"]), int(d["image_id"])) for d in detections}
    keep: dict[int, set[int]] = {}
    skipped = []
    for s in scene_ids:
        keep[s] = set()
        for im_id in sorted(ds.scene_json(s, SCENE_CAMERA_FILE)):
            if (s, im_id) not in with_target:
                reason = "no BOP19 target (no instance with visib_fract >= 0.1)"
            elif (s, im_id) not in with_detection:
                reason = "no detection (every target's visible mask empty or unreadable)"
            else:
                keep[s].add(im_id)
                continue
            skipped.append({"scene_id": s, "im_id": im_id, "reason": f"{reason}: the loader stops on such an image"})
    return keep, skipped


def _detections_dir_problems(out: Path, rel: str, name: str) -> list[str]:
    """GigaPose (HEAD) opens the first file of the folder whose name contains ``name``:
    any other such file there makes it ambiguous."""
    folder = (out / rel).parent
    others = sorted(p.name for p in folder.iterdir() if name in p.name and p.name != Path(rel).name)
    if not others:
        return []
    return [str(InputError(f"other files whose name contains {name!r} ({', '.join(others)}): GigaPose may open "
                           "one of them instead of the detections written here; remove them", folder))]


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
        refuse_rgb_in_path(out, "SAM-6D", "its loaders find sibling folders by replacing 'rgb' in image paths")
    root = out / name
    if root.resolve().is_relative_to(ds.root.resolve()) or ds.root.resolve().is_relative_to(root.resolve()):
        raise PoseforgeError(f"the export folder {root} and the dataset {ds.root} must not contain each other")
    # notes: what the user should know; problems: input left out, named; skipped: what the method would drop
    notes: list[str] = []
    problems: list[str] = []
    skipped: list[dict] = []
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
    if lay.fixed_depth_scale:
        found: set[float] = set()
        for s in ds.scene_ids():
            try:
                found.update(ds.depth_scale(s, i) for i in ds.image_ids(s)[:1])
            except InputError:
                continue  # a broken scene is reported below
        scales = sorted(found)
        if any(abs(v - lay.fixed_depth_scale[0]) > 1e-9 for v in scales):
            notes.append(f"depth_scale {scales} mm, not {lay.fixed_depth_scale[0]}: {lay.fixed_depth_scale[1]}")
    # scenes that can be read, then what the method sees of them
    scene_ids = []
    for scene_id in ds.scene_ids():
        try:
            _check_scene(ds.scene_dir(scene_id), ds.depth_dir)
        except InputError as e:  # one broken scene is left out, named, and never stops the others
            problems.append(f"scene {scene_id} not exported: {e}")
            continue
        scene_ids.append(scene_id)
    targets = ds.targets()
    targets = make_targets(ds, scene_ids) if targets is None else [t for t in targets if int(t["scene_id"]) in scene_ids]
    detections: list[dict] = []
    if lay.detections:
        found_dets = gt_detections(ds, scene_ids=scene_ids, check=lay.detection_check)
        detections, problems, skipped = found_dets.detections, problems + found_dets.problems, found_dets.skipped
    images: dict[int, set[int]] | None = None
    if lay.images_need_target_and_detection:
        images, left_out = _images_with_target_and_detection(ds, scene_ids, targets, detections)
        skipped += left_out
        scene_ids = [s for s in scene_ids if images[s]]
    split_dir = root / lay.split
    if split_dir.is_dir():
        for stale in split_dir.iterdir():  # a re-export of a smaller dataset leaves no extra scenes behind
            if stale.name not in {f"{s:06d}" for s in scene_ids}:
                if stale.is_symlink() or stale.is_file():
                    stale.unlink()
                else:
                    shutil.rmtree(stale)
    exported = []
    for scene_id in scene_ids:
        dst = split_dir / f"{scene_id:06d}"
        try:
            _place_scene(ds.scene_dir(scene_id), dst, ds.depth_dir, copy, None if images is None else images[scene_id])
        except InputError as e:
            problems.append(f"scene {scene_id} not exported: {e}")
            shutil.rmtree(dst, ignore_errors=True)
            continue
        exported.append(scene_id)

    def seen(scene_id: int, im_id: int) -> bool:
        return scene_id in exported and (images is None or im_id in images[scene_id])

    targets = [t for t in targets if seen(int(t["scene_id"]), int(t["im_id"]))]
    detections = [d for d in detections if seen(d["scene_id"], d["image_id"])]
    write_json(root / "camera.json", _camera_json(ds))
    write_json(root / TARGETS_FILE, targets, indent=None)  # MegaPose asserts every target image exists
    cnos_file = gigapose.CNOS_FILES.get(name, "")
    detections_rel = [p.format(name=name, cnos_file=cnos_file) for p in lay.detections]
    for rel in detections_rel:
        write_json(out / rel, detections, indent=None)
    if method == "gigapose":
        problems += _detections_dir_problems(out, detections_rel[0], name)
    manifest = {"format": EXPORT_FORMAT, "method": method, "checked_against": lay.checked_against, "name": name,
                "dataset": str(ds.root.resolve()), "split": ds.split, "depth_dir": ds.depth_dir, "copy": bool(copy),
                "scenes": exported, "detections": detections_rel, "n_detections": len(detections),
                "skipped": skipped, "notes": notes, "problems": problems}
    write_json(root / EXPORT_MANIFEST, manifest)
    howto = lay.howto.format(root=str(out.resolve()), name=name, cnos_file=cnos_file)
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
    ests = read_results_csv(path, rotation_problems=report.problems)  # R checked and snapped there
    report.n_expected = len(ests) + len(report.problems)
    for e in ests:
        try:
            size = model_size_m(ds, e.obj_id)
        except InputError as err:
            report.problems.append(str(err))
            continue
        preds.append(Prediction(e.scene_id, e.im_id, e.obj_id, e.R, np.asarray(e.t) / M_TO_MM, size=size,
                                score=e.score, time=e.time))
    return preds, report
