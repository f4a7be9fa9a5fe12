"""SAM-6D (JiehongLin/SAM-6D): the BOP layout its evaluation reads; BOP19 CSV back.

Taken from the public repository **JiehongLin/SAM-6D**, files

* ``SAM-6D/Pose_Estimation_Model/test_bop.py``: ``--dataset`` must be a key of its
  ``detetion_paths`` (ycbv, tudl, tless, lmo, itodd, icbin, hb); detections are read from
  ``../Instance_Segmentation_Model/log/sam/result_<dataset>.json``; results written to
  ``log/<exp>/<dataset>_eval_iter<iter>/result_<dataset>.csv`` (BOP19 lines, no header,
  t in mm);
* ``SAM-6D/Pose_Estimation_Model/provider/bop_test_dataset.py``: data under
  ``Data/BOP/<dataset>/test/<scene:06d>/`` (``scene_camera.json`` with ``cam_K`` and
  ``depth_scale``), models under ``Data/BOP/<dataset>/models`` (``models_cad`` for
  tless); each detection needs ``scene_id, image_id, category_id, bbox, score,
  segmentation`` (RLE ``counts``/``size``) and the first of an image ``time``;
* ``SAM-6D/Pose_Estimation_Model/utils/data_utils.py``: depth ``depth/<im:06d>.png``
  (``/ 1000 * depth_scale`` → m), RGB ``rgb/<im:06d>.png|.jpg``;
* ``SAM-6D/Pose_Estimation_Model/utils/bop_object_utils.py``: every ``models/*.ply`` is an
  object, templates ``Data/BOP-Templates/<dataset>/obj_XXXXXX/`` one per model; any
  ``symmetries_*`` key in ``models_info.json`` marks the object symmetric;
* ``SAM-6D/Instance_Segmentation_Model/run_inference.py`` and ``provider/base_bop.py``:
  split ``test`` (``test_primesense`` for hb/tless), the depth path found by replacing
  ``rgb`` with ``depth`` in the RGB path; ``model/detector.py`` reads point clouds from
  ``<dataset>/models/models_eval/obj_XXXXXX.ply`` with obj_ids 1..N (``idx + 1``);
  ``model/utils.py`` (``mask_to_rle``) the RLE format: uncompressed, column-major.
* ``SAM-6D/Render/render_bop_templates.py``: ``--dataset_name``; models from
  ``Data/BOP/<dataset>/models`` and ``models_info.json`` keys.
"""
from __future__ import annotations

from .bop_layout import BopMethodLayout

LAYOUT = BopMethodLayout(
    method="sam6d",
    dataset_names=("tudl", "ycbv", "icbin"),
    refused_names={
        "tless": "SAM-6D reads tless models from models_cad and its ISM the split test_primesense",
        "hb": "SAM-6D's ISM reads hb from the split test_primesense",
        "lmo": "SAM-6D maps lmo's object ids 1,5,6,8,9,10,11,12 to indices",
        "itodd": "itodd is read as gray .tif images",
    },
    split="test",
    model_dirs=("models", "models_eval", "models/models_eval"),
    detections="detections/result_{name}.json",
    howto="""SAM-6D on a poseforge benchmark exported as '{name}'
=====================================================
{root} is laid out as SAM-6D's Data/BOP folder: link it there, e.g.
    ln -s {root}/{name} SAM-6D/Data/BOP/{name}

1. Templates (BlenderProc, as for BOP datasets):
    cd SAM-6D/Render && blenderproc run render_bop_templates.py --dataset_name {name}
2. Detections. Either use the ground-truth detections written here (the oracle-detection
   setting: every GT instance with a visible mask, score 1):
    mkdir -p SAM-6D/Instance_Segmentation_Model/log/sam
    cp {root}/detections/result_{name}.json SAM-6D/Instance_Segmentation_Model/log/sam/
   or run SAM-6D's own segmentation (its ISM assumes obj_ids 1..N; see the export notes):
    cd SAM-6D/Instance_Segmentation_Model && python run_inference.py dataset_name={name}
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
