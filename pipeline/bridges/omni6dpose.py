"""A poseforge benchmark in the Omni6DPose frame layout, for GenPose++ and other
methods built on the Omni6DPose toolkit (results back: :mod:`pipeline.bridges.genpose`).

Layout checked against **Omni6DPose/GenPose2 at commit 1a1a907f** (2024-08-12) and the
toolkit it imports, **Omni6DPose/Omni6DPoseAPI** (cutoop, commit c1ed906), files
``common/data_loader.py`` (``Dataset.glob_prefix``: frames are found by
``**/*_color.png``, prefix = path minus ``color.png``; ``load_depth``: ``<prefix>depth.exr``,
first channel, **metres**; ``load_mask``: ``<prefix>mask.exr``, channel 2 when there are
three, ``uint8(value * 255)`` = the object's ``mask_id``), ``common/build/lib/cutoop/
image_meta.py`` (``<prefix>meta.json``: ``ImageMetaData`` — ``objects`` keyed
``"<mask_id>_<...>"``, each ``ObjectPoseInfo`` with ``meta`` (``oid``, ``class_name``,
``class_label`` 1-indexed, ``instance_path``, ``scale``, ``is_background``,
``bbox_side_len`` m), ``quaternion_wxyz``, ``translation`` m (object → camera),
``is_valid``; ``camera``: ``ViewInfo`` with ``intrinsics``), ``common/build/lib/cutoop/
obj_meta.py`` (``ObjectMetaData``: ``class_list``, ``instance_dict`` with ``tag.symmetry``
a ``SymLabel`` and ``dimensions``), and **Omni6DPose/GenPose2**, file
``datasets/datasets_omni6dpose.py`` (mode ``real`` globs ``<data_dir>/*/`` for
``**/*_color.png``, keeps every ``real_drop``-th frame of each folder, reads the object
meta from ``configs/real_obj_meta.json``; ``runners/evaluation_single.py`` sets
``load_per_object``: one item per ``is_valid`` object; depth above 1e3 m is set to 0;
``mask == mask_id``, the id being the number before ``_`` in the object's key; an
object absent from the object meta, with an empty mask or with at most one valid depth
pixel in its crop is replaced by the next item; the intrinsics' ``width`` / ``height``
must match the image, which scales ``K``).

Written by :func:`export_omni6dpose` under ``out``::

    <scene:06d>/<im:06d>_color.png     # the dataset's RGB
    <scene:06d>/<im:06d>_depth.exr     # float32 metres (0 = no data), from the dataset's depth_dir
    <scene:06d>/<im:06d>_mask.exr      # float32, mask_id / 255 on each GT instance's visible mask
    <scene:06d>/<im:06d>_meta.json     # ImageMetaData; mask_id = GT index in scene_gt + 1
    obj_meta.json                      # ObjectMetaData (GenPose2 reads it as configs/real_obj_meta.json)
    poseforge_omni6dpose.json          # manifest
    HOWTO_genpose.txt                  # running GenPose++'s evaluation on it

GenPose2's ``scripts/eval_single.sh`` passes ``--real_drop 3`` (every third frame of a
folder); the HOWTO says ``--real_drop 1``, since frames left out are scored as failures.

The object frame is poseforge's canonical frame (Omni6DPose's per-axis symmetry labels
use the same axis orders: poseforge's ``x/y/z: none|half|quarter|any`` map one to one).
``oid`` is the catalog id (``obj_XXXXXX`` without the sidecar), ``class_name`` the
category. EXR files are written with OpenCV (``OPENCV_IO_ENABLE_OPENEXR=1``, as the
toolkit sets).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset
from ..bop.schema import CAM_R_W2C, CAM_T_W2C, SCENE_CAMERA_FILE, SCENE_GT_FILE
from ..core.errors import InputError, PoseforgeError
from ..core.frames import M_TO_MM, invert_transform, make_transform
from ..core.io_utils import atomic_path, read_json, write_json
from ..core.symmetry import SymmetryError, parse_symmetry
from .common import model_size_m, write_rgb_png

MANIFEST = "poseforge_omni6dpose.json"
HOWTO = """GenPose++ (Omni6DPose/GenPose2) on a poseforge benchmark
=======================================================
{root} holds Omni6DPose frames (<scene>/<im>_color.png, _depth.exr, _mask.exr, _meta.json).

1. GenPose2 reads the object meta of real data from configs/real_obj_meta.json: keep a copy
   of it and put this export's there:
    cp GenPose2/configs/real_obj_meta.json GenPose2/configs/real_obj_meta.omni6dpose.json
    cp {root}/obj_meta.json GenPose2/configs/real_obj_meta.json
   (class labels are this benchmark's categories, 1-indexed in sorted order: {classes})
2. Evaluate as scripts/eval_single.sh does, with the data path and every frame:
    python runners/evaluation_single.py --data_path {root} --real_drop 1 --result_dir poseforge \
        --pretrained_score_model_path ... --pretrained_energy_model_path ... --pretrained_scale_model_path ...
3. Back in poseforge:
    poseforge import genpose results/evaluation_results/poseforge/detect_match.pkl \
        --dataset {dataset} --out genpose.json
    poseforge eval --dataset {dataset} --results genpose.json
"""


def quaternion_wxyz(R: np.ndarray) -> list[float]:
    """``R (3, 3)`` → unit quaternion ``[w, x, y, z]`` (scalar first, as Omni6DPose)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    return [float(w), float(x), float(y), float(z)]


def mask_value(mask_id: int) -> np.float32:
    """The float32 that the toolkit's ``load_mask`` (``uint8(v * 255)``, truncating) reads
    back as ``mask_id``: ``mask_id / 255`` nudged up where float rounding would drop it."""
    v = np.float32(mask_id) / np.float32(255)
    while int(np.array(v * np.float32(255), dtype=np.uint8)) != mask_id:
        v = np.nextafter(v, np.float32(1), dtype=np.float32)
    return v


def sym_label(label: str | None) -> dict:
    """poseforge symmetry label → Omni6DPose ``SymLabel`` fields ``{any, x, y, z}``."""
    s = parse_symmetry(label)
    return {"any": s.x == s.y == s.z == "any", "x": s.x, "y": s.y, "z": s.z}


def _write_exr(path: Path, img: np.ndarray) -> None:
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # read by OpenCV at the first EXR access
    import cv2

    with atomic_path(path) as tmp:  # the temporary name keeps the .exr suffix OpenCV needs
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(img, dtype=np.float32)):
            raise PoseforgeError(f"OpenCV could not write EXR {path} (built without OpenEXR?)")


def _objects_and_classes(ds: BopDataset) -> tuple[dict, dict]:
    """``{oid: {obj_id, class_name, size (m), symmetry}}`` of every GT instance's model and
    ``{class_name: 1-indexed label}`` over the sorted category names."""
    objects: dict[str, dict] = {}
    for scene_id in ds.scene_ids():
        for im_id in ds.image_ids(scene_id):
            for g in ds.gt(scene_id, im_id):
                oid = g.extra.get("catalog_id") or f"obj_{g.obj_id:06d}"
                if oid in objects:
                    continue
                size = g.extra.get("size")
                if size is None:
                    size = model_size_m(ds, g.obj_id)
                try:
                    sym = sym_label(g.extra.get("symmetry"))
                except SymmetryError as e:
                    raise InputError(f"image {im_id} instance {g.index}: {e}", ds.scene_dir(scene_id)) from None
                objects[oid] = {"obj_id": g.obj_id, "class_name": g.extra.get("category") or oid,
                                "size": [float(v) for v in size], "symmetry": sym}
    classes = sorted({o["class_name"] for o in objects.values()})
    return objects, {c: i + 1 for i, c in enumerate(classes)}


def _write_frame(ds: BopDataset, scene_id: int, im_id: int, prefix: Path, cam: dict, cam_path: Path, objects: dict,
                 label_of: dict, mask_dir: str) -> None:
    """The four files of one frame (see the module docstring)."""
    import cv2

    K = ds.camera_K(scene_id, im_id)
    w, h = ds.image_size(scene_id, im_id)
    depth_m = ds.depth_mm(scene_id, im_id) / M_TO_MM
    try:
        T_cam_world = (make_transform(np.reshape(cam[CAM_R_W2C], (3, 3)), np.asarray(cam[CAM_T_W2C]) / M_TO_MM)
                       if CAM_R_W2C in cam else np.eye(4))
    except (KeyError, ValueError, TypeError):
        raise InputError(f"image {im_id}: cam_R_w2c / cam_t_w2c malformed", cam_path) from None
    T_world_cam = invert_transform(T_cam_world)
    mask_img = np.zeros(depth_m.shape, np.float32)
    meta_objects = {}
    for g in ds.gt(scene_id, im_id):
        mask_id = g.index + 1
        if mask_id > 255:
            raise InputError(f"image {im_id}: more than 255 instances do not fit Omni6DPose's uint8 mask ids",
                             ds.scene_dir(scene_id) / SCENE_GT_FILE)
        mpath = ds.scene_dir(scene_id) / mask_dir / f"{im_id:06d}_{g.index:06d}.png"
        mask = cv2.imread(str(mpath), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise InputError("mask missing or unreadable", mpath)
        mask_img[mask > 0] = mask_value(mask_id)
        oid = g.extra.get("catalog_id") or f"obj_{g.obj_id:06d}"
        o = objects[oid]
        R, t = g.R, g.t / M_TO_MM
        T_world_obj = T_world_cam @ make_transform(R, t)
        meta_objects[f"{mask_id}_{oid}"] = {
            "meta": {"oid": oid, "class_name": o["class_name"], "class_label": label_of[o["class_name"]],
                     "instance_path": str(ds.model_path(g.obj_id).resolve()), "scale": [1.0, 1.0, 1.0],
                     "is_background": False, "bbox_side_len": o["size"]},
            "quaternion_wxyz": quaternion_wxyz(R), "translation": [float(v) for v in t],
            "is_valid": bool(mask.any()), "id": mask_id, "material": [],
            "world_quaternion_wxyz": quaternion_wxyz(T_world_obj[:3, :3]),
            "world_translation": [float(v) for v in T_world_obj[:3, 3]],
        }
    write_rgb_png(ds, scene_id, im_id, Path(f"{prefix}color.png"))
    _write_exr(Path(f"{prefix}depth.exr"), depth_m.astype(np.float32))
    _write_exr(Path(f"{prefix}mask.exr"), mask_img)
    write_json(Path(f"{prefix}meta.json"), {  # written last: a frame with its meta is complete
        "objects": meta_objects,
        "camera": {"quaternion": quaternion_wxyz(T_world_cam[:3, :3]),
                   "translation": [float(v) for v in T_world_cam[:3, 3]],
                   "intrinsics": {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]),
                                  "cy": float(K[1, 2]), "width": int(w), "height": int(h)},
                   "scene_obj_path": "", "background_image_path": "", "background_depth_path": "",
                   "distances": [], "kind": "poseforge"},
        "scene_dataset": "poseforge", "env_param": {}, "face_up": True, "concentrated": False,
        "comments": f"exported by poseforge from {ds.root.resolve()}", "runtime_seed": 0,
        "baseline_dis": 0, "emitter_dist_l": 0,
    })


def export_omni6dpose(ds: BopDataset, out: str | Path, mask_dir: str = "mask_visib") -> dict:
    """Write ``ds`` in the Omni6DPose frame layout under ``out`` (above); returns the
    manifest. A frame that cannot be read is left out and named under ``problems``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    objects, label_of = _objects_and_classes(ds)
    n_frames, problems = 0, []
    for scene_id in ds.scene_ids():
        cam_path = ds.scene_dir(scene_id) / SCENE_CAMERA_FILE
        try:
            scene_cams = read_json(cam_path)
            im_ids = ds.image_ids(scene_id)
        except InputError as e:
            problems.append(str(e))
            continue
        for im_id in im_ids:
            prefix = out / f"{scene_id:06d}" / f"{im_id:06d}_"
            try:
                _write_frame(ds, scene_id, im_id, prefix, scene_cams.get(str(im_id), {}), cam_path, objects, label_of,
                             mask_dir)
                n_frames += 1
            except InputError as e:  # one broken frame is left out (its files removed) and named
                problems.append(str(e))
                for f in prefix.parent.glob(f"{prefix.name}*"):
                    f.unlink()
    write_json(out / "obj_meta.json", {
        "class_list": [{"name": c, "label": label, "stat": {},
                        "instance_ids": sorted(k for k, o in objects.items() if o["class_name"] == c)}
                       for c, label in label_of.items()],
        "instance_dict": {oid: {"object_id": oid, "source": "poseforge", "name": oid,
                                "obj_path": str(ds.model_path(o["obj_id"]).resolve()),
                                "tag": {"datatype": "test", "sceneChanger": False, "symmetry": o["symmetry"],
                                        "materialOptions": [], "upAxis": ["y"]},
                                "class_label": label_of[o["class_name"]], "class_name": o["class_name"],
                                "dimensions": o["size"]}
                          for oid, o in sorted(objects.items())},
    })
    manifest = {"format": "poseforge.omni6dpose-export/1", "dataset": str(ds.root.resolve()), "split": ds.split,
                "depth_dir": ds.depth_dir, "mask_dir": mask_dir, "n_frames": n_frames, "classes": label_of,
                "problems": problems}
    write_json(out / MANIFEST, manifest)
    with atomic_path(out / "HOWTO_genpose.txt") as tmp:
        tmp.write_text(HOWTO.format(root=out.resolve(), classes=label_of, dataset=ds.root.resolve()), encoding="utf-8")
    return manifest
