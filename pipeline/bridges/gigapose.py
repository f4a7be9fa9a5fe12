"""GigaPose (nv-nguyen/gigapose): the BOP layout its test loader reads; BOP19 CSV back.

Taken from the public repository **nv-nguyen/gigapose**, files

* ``src/dataloader/test.py`` (``GigaPoseTestSet``): the dataset at
  ``<root_dir>/<dataset_name>/``, split ``test`` (``test_primesense`` for hb/tless), read
  as a webdataset (``WebSceneDataset(<dataset>/<split>)``); models
  ``<dataset>/models/models_info.json`` (``models_cad`` for tless);
* ``configs/data/bop.yaml``: ``root_dir: ${machine.root_dir}/datasets/``;
* ``src/utils/inout.py`` (``load_test_list_and_cnos_detections``): targets
  ``<root_dir>/<dataset>/test_targets_bop19.json``; detections
  ``<root_dir>/cnos-fastsam/<file name of src/utils/dataset.py cnos_detections[dataset]>``,
  grouped by ``scene_id`` / ``image_id``, matched on ``category_id``, sorted by ``score``,
  with ``time``, ``bbox`` and ``segmentation`` (RLE, decoded by bop_toolkit's
  ``pycoco_utils.rle_to_binary_mask``); results saved as BOP19 CSV with a header;
* ``src/custom_megapose/web_scene_dataset.py`` (``load_scene_ds_obs``): depth =
  PNG / ``depth_scale`` of ``configs/data/bop.yaml`` (10.0, i.e. PNG units of 0.1 mm, as
  poseforge's default ``depth_scale`` 0.1), not the per-image ``depth_scale``;
* ``src/scripts/convert_scenewise_to_imagewise.py``: the scenewise → imagewise step
  (``--input``, ``--output``, ``--nprocs``) before the webdataset conversion.
"""
from __future__ import annotations

from .bop_layout import BopMethodLayout

#: ``src/utils/dataset.py`` ``cnos_detections``: the detection file GigaPose opens per dataset.
CNOS_FILES = {
    "tudl": "cnos-fastsam_tudl-test_c48a2a95-1b41-4a51-9920-a667cb3d7149.json",
    "ycbv": "cnos-fastsam_ycbv-test_f4f2127c-6f59-447c-95b3-28e1e591f1a1.json",
    "icbin": "cnos-fastsam_icbin-test_f21a9faf-7ef2-4325-885f-f4b6460f4432.json",
}

LAYOUT = BopMethodLayout(
    method="gigapose",
    dataset_names=tuple(CNOS_FILES),
    refused_names={
        "tless": "GigaPose reads tless models from models_cad and the split test_primesense",
        "hb": "GigaPose reads hb from test_primesense and without ground truth",
        "lmo": "GigaPose maps lmo's object ids to indices",
        "itodd": "GigaPose reads itodd without ground truth",
    },
    split="test",
    model_dirs=("models", "models_eval"),
    detections="cnos-fastsam/{cnos_file}",
    fixed_depth_scale=(0.1, "GigaPose divides depth PNGs by data.test.dataloader.depth_scale (10.0 = 0.1 mm "
                            "units); set it to 1 / depth_scale of this dataset"),
    howto="""GigaPose on a poseforge benchmark exported as '{name}'
======================================================
{root} is laid out as GigaPose's datasets/ folder ({name}/ and cnos-fastsam/): point
machine.root_dir at its parent or link the two folders into gigapose/datasets/.

1. GigaPose reads the test split as a webdataset at datasets/{name}/test. Convert the
   scenewise split written here with GigaPose's scripts (keep a copy of the scenewise
   folder, e.g. move it to test_scenewise first):
    python -m src.scripts.convert_scenewise_to_imagewise --input .../{name}/test_scenewise \\
        --output .../{name}/test_imagewise --nprocs 4
   then src/scripts/convert_imagewise_to_webdataset.py into .../{name}/test
2. Templates: GigaPose's src/scripts/render_bop_templates.py for '{name}'.
3. Detections: cnos-fastsam/{cnos_file} holds the ground-truth detections (oracle
   setting: every GT instance with a visible mask, score 1) under the file name GigaPose
   opens for '{name}'.
4. Run GigaPose's test with test_dataset_name={name}; its CSV (BOP19) goes to
    poseforge eval --dataset <the poseforge dataset> --results <csv> --protocol bop19   # BOP AR table
   or poseforge import bop-csv <csv> --dataset <the poseforge dataset> --out gigapose.json
""",
)
