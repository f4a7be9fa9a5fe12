"""MegaPose (megapose6d/megapose6d): the BOP layout its scene loader reads; BOP19 CSV back.

Checked against **megapose6d/megapose6d at commit f3b8e124** (2024-12-12). What it reads
(paths under ``src/megapose/``):

* ``datasets/datasets_cfg.py`` (``make_scene_dataset``): ``"<name>.bop19"`` reads
  ``BOP_DS_DIR/<name>`` split ``test`` (``test_primesense`` for hb/tless) with labels
  ``"<name>-obj_XXXXXX"``, then ``keep_bop19`` keeps the images of
  ``test_targets_bop19.json`` and **asserts** that every target image is in the split;
  ``make_object_dataset`` reads ``BOP_DS_DIR/<name>/models`` (lmo reads lm's models,
  tless ``models_cad``); the Panda3D renderer ``BOP_PANDA3D_DS_DIR/<name>/models``;
* ``datasets/bop_object_datasets.py`` (``BOPObjectDataset``): every key of
  ``models_info.json`` is an object ``obj_XXXXXX.ply`` in **mm** with its ``diameter``
  and optional ``symmetries_discrete`` / ``symmetries_continuous``;
* ``datasets/bop_scene_dataset.py`` (``BOPDataset``): **every** entry of the split folder
  is a scene named by its integer id (``int(name)``) holding ``scene_camera.json`` (its
  keys are the images), ``scene_gt.json`` and ``scene_gt_info.json``; per image
  ``cam_K``, ``depth_scale``, optional ``cam_R_w2c`` / ``cam_t_w2c`` (mm × 0.001);
  ``cam_R_m2c`` / ``cam_t_m2c`` (mm × 0.001 → m), ``bbox_visib`` and ``bbox_obj``
  (``[x, y, w, h]`` → corners), ``visib_fract``; ``rgb/<im:06d>.png`` (``.jpg``, ``.tif``),
  ``mask_visib/<im:06d>_all.png`` or ``mask_visib/<im:06d>_<k:06d>.png`` (**255** =
  instance ``k``), ``depth/<im:06d>.png`` × ``depth_scale`` / 1000 → m. It writes
  ``per_view_annotations/`` into scene folders (so scene folders are real folders here);
* ``scripts/run_full_megapose_eval.py``, ``evaluation/prediction_runner.py``: the
  detection type is ``gt`` (one detection per GT instance, its box = ``bbox_visib``) or
  ``detector`` (its own trained detector, ``detector_run_id``). **There is no input for
  external detections**, so no detections file is written for it.
"""
from __future__ import annotations

from .bop_layout import BopMethodLayout

LAYOUT = BopMethodLayout(
    method="megapose",
    checked_against="megapose6d/megapose6d@f3b8e124",
    dataset_names=("tudl", "ycbv", "icbin"),
    refused_names={
        "tless": "MegaPose reads tless from test_primesense and models_cad",
        "hb": "MegaPose reads hb from test_primesense",
        "lmo": "MegaPose reads lmo's models from lm/models",
    },
    split="test",
    model_dirs=("models", "models_eval"),
    detections=(),
    howto="""MegaPose on a poseforge benchmark exported as '{name}'
======================================================
Checked against megapose6d/megapose6d at commit f3b8e124.
{root} is laid out as MegaPose's bop_datasets folder (BOP_DS_DIR): link {root}/{name}
there. MegaPose finds it as the scene dataset '{name}.bop19' and the objects '{name}'
(BOP models, mm); its Panda3D renderer reads '{name}.panda3d' (BOP_PANDA3D_DS_DIR), made
from these models with MegaPose's model conversion.

Detections: MegaPose has no input for external detections (ground truth or another
detector's), so none are written for it. Its evaluation
(src/megapose/scripts/run_full_megapose_eval.py) either builds one detection per GT
instance from scene_gt_info.json bbox_visib (detection type 'gt': the oracle setting,
including instances with an empty visible mask, bbox_visib [-1, -1, -1, -1]) or runs its
own trained detector (type 'detector', a detector_run_id trained for the dataset).

Results: MegaPose's BOP19 CSV goes to
    poseforge eval --dataset <the poseforge dataset> --results <csv> --protocol bop19   # BOP AR table
or  poseforge import bop-csv <csv> --dataset <the poseforge dataset> --out megapose.json
""",
)
