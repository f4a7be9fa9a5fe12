"""MegaPose (megapose6d/megapose6d): the BOP layout its scene loader reads; BOP19 CSV back.

Taken from the public repository **megapose6d/megapose6d**, files

* ``src/megapose/datasets/datasets_cfg.py`` (``make_scene_dataset``): ``"<name>.bop19"``
  reads ``BOP_DS_DIR/<name>`` split ``test`` (``test_primesense`` for hb/tless) and keeps
  the images of ``test_targets_bop19.json`` (``keep_bop19`` asserts every target image
  exists); ``make_object_dataset`` reads ``BOP_DS_DIR/<name>/models`` (lmo reads lm's
  models, tless ``models_cad``);
* ``src/megapose/datasets/bop_scene_dataset.py`` (``BOPDataset``): **every** entry of
  the split folder is a scene named by its integer id; per scene ``scene_camera.json``
  (``cam_K``, ``depth_scale``, optional ``cam_R_w2c``/``cam_t_w2c`` in mm),
  ``scene_gt.json``, ``scene_gt_info.json`` (``bbox_visib``, ``bbox_obj``,
  ``visib_fract``); ``rgb/<im:06d>.png|.jpg``, ``mask_visib/<im:06d>_<k:06d>.png``
  (255 = object), ``depth/<im:06d>.png`` × ``depth_scale`` / 1000 → m. It writes
  ``per_view_annotations/`` into scene folders (so scene folders are real folders here).
"""
from __future__ import annotations

from .bop_layout import BopMethodLayout

LAYOUT = BopMethodLayout(
    method="megapose",
    dataset_names=("tudl", "ycbv", "icbin"),
    refused_names={
        "tless": "MegaPose reads tless from test_primesense and models_cad",
        "hb": "MegaPose reads hb from test_primesense",
        "lmo": "MegaPose reads lmo's models from lm/models",
    },
    split="test",
    model_dirs=("models", "models_eval"),
    detections="detections/{name}_gt_detections.json",
    howto="""MegaPose on a poseforge benchmark exported as '{name}'
======================================================
{root} is laid out as MegaPose's bop_datasets folder (BOP_DS_DIR): link {root}/{name}
there. MegaPose finds it as the scene dataset '{name}.bop19' and the objects '{name}'
(BOP models, mm); its Panda3D renderer reads '{name}.panda3d' (BOP_PANDA3D_DS_DIR), made
from these models with MegaPose's model conversion.

Detections: detections/{name}_gt_detections.json holds the ground-truth detections
(oracle setting) in the BOP 2023 default-detections format (scene_id, image_id,
category_id, bbox [x, y, w, h], score, time, segmentation RLE), for a MegaPose run fed
with external detections.

Results: MegaPose's BOP19 CSV goes to
    poseforge eval --dataset <the poseforge dataset> --results <csv> --protocol bop19   # BOP AR table
or  poseforge import bop-csv <csv> --dataset <the poseforge dataset> --out megapose.json
""",
)
