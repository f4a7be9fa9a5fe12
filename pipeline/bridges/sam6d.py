"""SAM-6D (JiehongLin/SAM-6D): the BOP layout its evaluation reads; BOP19 CSV back.

Checked against **JiehongLin/SAM-6D at commit 1c2543b3** (2024-07-09). What its pose
estimation model (PEM) reads, file by file (paths under ``SAM-6D/``):

* ``Pose_Estimation_Model/test_bop.py``: ``--dataset`` must be a key of its
  ``detetion_paths`` (ycbv, tudl, tless, lmo, itodd, icbin, hb); detections are read from
  ``../Instance_Segmentation_Model/log/sam/result_<dataset>.json``; results written to
  ``log/<exp>/<dataset>_eval_iter<iter>/result_<dataset>.csv`` (BOP19 lines, no header,
  ``t`` in mm: the network's metres × 1000);
* ``Pose_Estimation_Model/config/base.yaml`` (``test_dataset``): ``data_dir ../Data/BOP``,
  ``template_dir ../Data/BOP-Templates``, ``minimum_n_point: 8``, ``seg_filter_score: 0.25``,
  ``n_template_view: 42``;
* ``Pose_Estimation_Model/provider/bop_test_dataset.py`` (``BOPTestset``): data under
  ``<data_dir>/<dataset>/test/<scene:06d>/``, models ``<data_dir>/<dataset>/models``
  (``models_cad`` for tless). Detections are grouped by ``<scene:06d>_<image:06d>`` (int
  ``scene_id``, ``image_id``); an image is one item, and of its detections only those with
  ``score > seg_filter_score`` are tried. Per detection: ``category_id`` must be an obj_id
  of ``models/*.ply``; ``scene_camera.json`` ``[str(image_id)]`` gives ``cam_K`` (3x3) and
  ``depth_scale``; ``segmentation`` (``{counts, size: [h, w]}``, uncompressed RLE, decoded
  by pycocotools) AND depth > 0 is the mask. **Filters**: the detection is dropped when the
  mask has ``<= minimum_n_point`` pixels, or when, after the square crop of
  ``utils/data_utils.py`` ``get_bbox`` (side = the mask box's longer side, at most the
  image's shorter side, centred on the box, shifted into the image), fewer than
  ``minimum_n_point`` of the crop's back-projected points (float32, metres) lie within
  ``0.6 × diameter`` (``models_info.json`` ``diameter`` mm / 1000) of their centroid. An
  image whose detections are all dropped makes ``__getitem__`` index an empty list
  (``IndexError``) and stops the run; ``time`` of an image's first detection is read;
* ``Pose_Estimation_Model/utils/data_utils.py``: depth ``depth/<im:06d>.png`` (``.tif``
  second) opened with PIL, ``/ 1000 × depth_scale`` → metres; RGB ``rgb/<im:06d>.jpg``, then
  ``.png``, then ``gray/<im:06d>.tif``;
* ``Pose_Estimation_Model/utils/bop_object_utils.py``: every ``models/*.ply`` is an object
  (obj_id from the file name); template folders ``<template_dir>/<dataset>/*`` are matched
  to them in sorted order and must be as many (asserted); ``rgb_<i>.png``, ``mask_<i>.png``
  (255), ``xyz_<i>.npy`` (mm) in each; any ``symmetries_*`` key marks the object symmetric;
* ``Render/render_bop_templates.py``: ``--dataset_name``; renders one template folder
  ``Data/BOP-Templates/<dataset>/obj_XXXXXX/`` per ``models_info.json`` key from
  ``Data/BOP/<dataset>/models/obj_XXXXXX.ply``.

Its instance segmentation model (ISM, ``Instance_Segmentation_Model/``) is **not a
supported route** for a poseforge export: ``provider/base_bop.py`` hard-codes
``OBJ_IDS`` per dataset name (``tudl``: ``[1, 2, 3]``, ``icbin``: ``[1, 2]``, ``ycbv``:
1..21); its default onboarding (``configs/model/ISM_sam.yaml`` ``rendering_type: pbr``,
``provider/bop_pbr.py``) picks reference images from ``<dataset>/train_pbr`` (scenes with
``visib_fract > 0.8`` per object), which a test benchmark does not have; the
``pyrender`` alternative reads templates ``templates_pyrender/<dataset>/obj_XXXXXX/``
that no SAM-6D script writes, and ``model/detector.py`` then reads
``<dataset>/models/obj_<idx + 1>.ply`` and writes ``category_id = idx + 1``. The export
therefore writes ground-truth detections (the oracle-detection setting) in the file the
PEM opens, filtered as above.
"""
from __future__ import annotations

import numpy as np

from .bop_layout import BopMethodLayout

MIN_POINTS = 8  # config/base.yaml test_dataset.minimum_n_point
SEG_FILTER_SCORE = 0.25  # config/base.yaml test_dataset.seg_filter_score (exported detections score 1)
RADIUS_FACTOR = 0.6  # points farther than this × diameter from the centroid are outliers


def crop_window(mask: np.ndarray) -> tuple[int, int, int, int]:
    """``(r0, r1, c0, c1)`` (end-exclusive) of the square crop SAM-6D takes around a
    non-empty ``mask (h, w)`` (module docstring, ``get_bbox``)."""
    h, w = mask.shape
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    r_lo, r_hi, c_lo, c_hi = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    side = min(max(r_hi - r_lo, c_hi - c_lo), min(h, w))
    half = side // 2
    r_mid, c_mid = (r_lo + r_hi) // 2, (c_lo + c_hi) // 2
    window = []
    for mid, size in ((r_mid, h), (c_mid, w)):
        lo, hi = mid - half, mid + half
        if lo < 0:  # shifted back into the image, keeping its side
            lo, hi = 0, hi - lo
        if hi > size:
            lo, hi = lo - (hi - size), size
        window += [lo, hi]
    return window[0], window[1], window[2], window[3]


def drop_reason(mask: np.ndarray, depth_m: np.ndarray, K: np.ndarray, diameter_m: float) -> str | None:
    """Why SAM-6D's ``BOPTestset.get_instance`` drops a detection, or ``None`` when it
    keeps it. ``mask (h, w)`` bool, ``depth_m (h, w)`` metres (0 = no data), ``K (3, 3)``,
    ``diameter_m`` the model's diameter (m)."""
    valid = np.asarray(mask, dtype=bool) & (np.asarray(depth_m) > 0)
    n_valid = int(valid.sum())
    if n_valid <= MIN_POINTS:
        return f"{n_valid} visible pixels with depth > 0: SAM-6D needs more than {MIN_POINTS}"
    r0, r1, c0, c1 = crop_window(valid)
    rows, cols = np.nonzero(valid[r0:r1, c0:c1])
    z = np.asarray(depth_m, dtype=np.float32)[rows + r0, cols + c0]
    f32 = np.float32
    x = (cols.astype(f32) + f32(c0) - f32(K[0, 2])) * z / f32(K[0, 0])
    y = (rows.astype(f32) + f32(r0) - f32(K[1, 2])) * z / f32(K[1, 1])
    pts = np.stack([x, y, z], axis=1)
    near = int((np.linalg.norm(pts - pts.mean(axis=0), axis=1) < RADIUS_FACTOR * diameter_m).sum()) if len(pts) else 0
    if near < MIN_POINTS:
        return (f"{near} depth points within {RADIUS_FACTOR} x diameter of their centroid: SAM-6D needs "
                f"{MIN_POINTS}")
    return None


LAYOUT = BopMethodLayout(
    method="sam6d",
    checked_against="JiehongLin/SAM-6D@1c2543b3",
    dataset_names=("tudl", "ycbv", "icbin"),
    refused_names={
        "tless": "SAM-6D reads tless models from models_cad and its ISM the split test_primesense",
        "hb": "SAM-6D's ISM reads hb from the split test_primesense",
        "lmo": "SAM-6D maps lmo's object ids 1,5,6,8,9,10,11,12 to indices",
        "itodd": "itodd is read as gray .tif images",
    },
    split="test",
    model_dirs=("models", "models_eval"),  # the PEM and the renderer read models/; bop_toolkit's evaluation models_eval/
    detections=("detections/result_{name}.json",),
    detection_check=drop_reason,
    howto="""SAM-6D on a poseforge benchmark exported as '{name}'
=====================================================
Checked against JiehongLin/SAM-6D at commit 1c2543b3.
{root} is laid out as SAM-6D's Data/BOP folder: link it there, e.g.
    ln -s {root}/{name} SAM-6D/Data/BOP/{name}

1. Templates (BlenderProc, as for BOP datasets; one folder per model, as the pose model asserts):
    cd SAM-6D/Render && blenderproc run render_bop_templates.py --dataset_name {name}
2. Detections: the ground-truth detections written here (the oracle-detection setting:
   every GT instance with a visible mask, score 1), in the file the pose model opens:
    mkdir -p SAM-6D/Instance_Segmentation_Model/log/sam
    cp {root}/detections/result_{name}.json SAM-6D/Instance_Segmentation_Model/log/sam/
   Detections SAM-6D's loader would drop (8 or fewer visible pixels with depth, or fewer
   than 8 depth points near their centroid) are left out and listed under "skipped" in
   {name}/poseforge_export.json: an image left with none would stop test_bop.py. They are
   scored as failures. Exporting with --depth-dir depth_gt (sensor-free depth) drops fewer.
   SAM-6D's own segmentation (Instance_Segmentation_Model/run_inference.py) is NOT
   supported on this export: it hard-codes the obj_ids of each BOP dataset name and takes
   its reference images from <dataset>/train_pbr, which a test benchmark does not have.
3. Pose estimation:
    cd SAM-6D/Pose_Estimation_Model && python test_bop.py --gpus 0 --dataset {name}
   (add --checkpoint_path ... as in SAM-6D's README). The CSV lands in
   log/<exp>/{name}_eval_iter000000/result_{name}.csv
4. Back in poseforge:
    poseforge eval --dataset <the poseforge dataset> --results result_{name}.csv --protocol bop19   # BOP AR table
   or, for the ObjaversePose table with the model's box size:
    poseforge import bop-csv result_{name}.csv --dataset <the poseforge dataset> --out sam6d.json
""",
)
