"""GigaPose (nv-nguyen/gigapose): the BOP layout its test loader reads; BOP19 CSV back.

Checked against **nv-nguyen/gigapose at commit 17fcf97f** (2025-01-06). What it reads:

* ``test.py``: ``test_dataset_name``, ``test_setting`` (``configs/test.yaml``:
  ``localization``), and ``load_gt = False`` for testing (the detections give the boxes
  and masks);
* ``configs/data/bop.yaml``: ``root_dir: ${machine.root_dir}/datasets/``, ``depth_scale:
  10.0``;
* ``src/dataloader/test.py`` (``GigaPoseTestSet``): the dataset at
  ``<root_dir>/<dataset_name>/``, split ``test`` (``test_primesense`` for hb/tless), read
  as a webdataset (``WebSceneDataset(<dataset>/<split>)``, its ``key_to_shard.json``);
  models ``<dataset>/models/models_info.json`` (``models_cad`` for tless). For each image
  of the webdataset it looks up ``test_list["<scene:06d>_<im:06d>"]`` and
  ``cnos_dets[...]`` (a ``KeyError`` when absent); a detection's ``score`` is its
  ``visib_fract``, ``bbox`` its box, ``category_id`` its label and ``segmentation`` is
  decoded by bop_toolkit's ``pycoco_utils.rle_to_binary_mask``;
* ``src/utils/inout.py`` (``load_test_list_and_cnos_detections``): at HEAD the
  detections are the one file in
  ``<root_dir>/default_detections/core19_model_based_unseen/cnos-fastsam/`` whose name
  contains the dataset name (the first such entry of ``os.listdir``); before commit
  66b58a6 (2024-05-24) it opened ``<root_dir>/cnos-fastsam/<cnos_detections[dataset]>``
  (``src/utils/dataset.py``). Detections are grouped by ``scene_id`` / ``image_id``;
  in the ``localization`` setting targets come from
  ``<root_dir>/<dataset>/test_targets_bop19.json``, each target takes the image's
  detections of its ``obj_id`` (all of the image's, relabelled, when there are none),
  sorted by ``score``, the first 16 (32 for icbin), and it is **asserted** that every
  target image has detections. Results are saved as BOP19 CSV with a header;
* ``src/scripts/convert_scenewise_to_imagewise.py``: the images of a scene are the keys
  of its ``scene_camera.json`` (``scene_gt``, ``scene_gt_info``, masks, ``rgb``,
  ``depth`` per image; ``--nprocs`` must be > 0: the single-process branch calls the
  converter without its key template); ``convert_imagewise_to_webdataset.py`` then packs
  every image key of that folder;
* ``src/custom_megapose/web_scene_dataset.py`` (``load_scene_ds_obs``): ``rgb.png|jpg``,
  depth = ``depth.png`` / ``depth_scale`` of ``configs/data/bop.yaml`` (10.0, i.e. PNG
  units of 0.1 mm, as poseforge's default ``depth_scale`` 0.1), not the per-image
  ``depth_scale``; ``camera.json`` ``cam_K``, optional ``cam_R_w2c`` / ``cam_t_w2c``.

So every image of the exported split must have a BOP19 target and a detection: the
export lists only those images in the scene files (``scene_camera.json``,
``scene_gt.json``, ``scene_gt_info.json`` written as filtered copies) and names the others
under ``skipped``. Detections are written under both paths.
"""
from __future__ import annotations

from .bop_layout import BopMethodLayout

#: ``src/utils/dataset.py`` ``cnos_detections``: the detection file GigaPose opens per
#: dataset before 66b58a6; each name contains the dataset name, as HEAD looks for.
CNOS_FILES = {
    "tudl": "cnos-fastsam_tudl-test_c48a2a95-1b41-4a51-9920-a667cb3d7149.json",
    "ycbv": "cnos-fastsam_ycbv-test_f4f2127c-6f59-447c-95b3-28e1e591f1a1.json",
    "icbin": "cnos-fastsam_icbin-test_f21a9faf-7ef2-4325-885f-f4b6460f4432.json",
}
#: the folder HEAD lists for the detection file of a BOP19 core dataset
DEFAULT_DETECTIONS_DIR = "default_detections/core19_model_based_unseen/cnos-fastsam"
LEGACY_DETECTIONS_DIR = "cnos-fastsam"

LAYOUT = BopMethodLayout(
    method="gigapose",
    checked_against="nv-nguyen/gigapose@17fcf97f",
    dataset_names=tuple(CNOS_FILES),
    refused_names={
        "tless": "GigaPose reads tless models from models_cad and the split test_primesense",
        "hb": "GigaPose reads hb from test_primesense and without ground truth",
        "lmo": "GigaPose maps lmo's object ids to indices",
        "itodd": "GigaPose reads itodd without ground truth",
    },
    split="test",
    model_dirs=("models", "models_eval"),
    detections=(f"{DEFAULT_DETECTIONS_DIR}/{{cnos_file}}", f"{LEGACY_DETECTIONS_DIR}/{{cnos_file}}"),
    images_need_target_and_detection=True,
    fixed_depth_scale=(0.1, "GigaPose divides depth PNGs by data.test.dataloader.depth_scale (10.0 = 0.1 mm "
                            "units); set it to 1 / depth_scale of this dataset"),
    howto="""GigaPose on a poseforge benchmark exported as '{name}'
======================================================
Checked against nv-nguyen/gigapose at commit 17fcf97f.
{root} is laid out as GigaPose's datasets/ folder ({name}/, default_detections/ and the
older cnos-fastsam/): point machine.root_dir at its parent or link the folders into
gigapose/datasets/.

1. GigaPose reads the test split as a webdataset at datasets/{name}/test. Convert the
   scenewise split written here with GigaPose's scripts (keep a copy of the scenewise
   folder, e.g. move it to test_scenewise first; --nprocs must be at least 1):
    python -m src.scripts.convert_scenewise_to_imagewise --input .../{name}/test_scenewise \\
        --output .../{name}/test_imagewise --nprocs 4
   then src/scripts/convert_imagewise_to_webdataset.py into .../{name}/test
   The scene files list only images with a BOP19 target and a detection (GigaPose stops on
   any other); the others are listed under "skipped" in {name}/poseforge_export.json.
2. Templates: GigaPose's src/scripts/render_bop_templates.py for '{name}'.
3. Detections: the ground-truth detections (oracle setting: every GT instance with a
   visible mask, score 1) are written where GigaPose looks for '{name}':
   default_detections/core19_model_based_unseen/cnos-fastsam/{cnos_file} (current code:
   that folder must hold no other file whose name contains '{name}') and
   cnos-fastsam/{cnos_file} (code before May 2024).
4. Run GigaPose's test with test_dataset_name={name}; its CSV (BOP19) goes to
    poseforge eval --dataset <the poseforge dataset> --results <csv> --protocol bop19   # BOP AR table
   or poseforge import bop-csv <csv> --dataset <the poseforge dataset> --out gigapose.json
""",
)
