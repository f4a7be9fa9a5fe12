"""Golden evaluation outputs: a tiny ray-cast benchmark, deterministic methods run through
``poseforge predict``, every protocol scored through ``poseforge eval``, and the sha256 of
every file written (``results.json``, ``instances_*.json``, table CSVs, ``tables.txt``,
the PNG plots) and of the printed text compared with ``tests/golden/eval_digests.json``.

The safety net of refactors of :mod:`pipeline.evaluation` that must not change behaviour
(issue 13: results as types): JSON keys, their order and values (to 10 significant
digits: the last bits are the CPU's, see ``golden_digests``), table layout and CSV values
must stay identical. Methods: ``noisy-oracle`` (seeded noise;
category-level and reference-based, the latter leaving the anchors out of scoring) and
``depth-box`` for ObjaversePose, the oracle's poses as BOP CSVs for BOP19 (with VSD, and
without) and for ObjaversePose with and without ``--oracle-size``, ``depth-icp-relative``
for relative rotation (on the canonical pair list; a file-listed subset; the canonical list
with one answer missing and one pair outside it); one prediction file carries shape
points (Chamfer) and an unmatched prediction. The
per-query wall times ``predict`` records are run-specific: they are replaced by fixed
values before scoring (the mean-time columns still see real numbers). Text has the run's
temporary folder replaced by ``<ROOT>`` before hashing. The plots are bit-stable run to
run with this machine's matplotlib (checked twice); another matplotlib or FreeType may
change the PNGs alone, which the failure message makes plain (only ``*.png`` listed).

No Blender: the benchmark is ray-cast (``benchmark_fixtures.make_dataset``).
Regenerate the digests only for an intended behaviour change, and say why in the commit::

    POSEFORGE_UPDATE_GOLDEN=1 .venv/bin/python -m pytest -q tests/test_golden_eval.py
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from benchmark_fixtures import make_dataset
from golden_digests import assert_matches_golden, digest, file_digest

from pipeline.bop.reader import BopDataset
from pipeline.bop.results import BopEstimate, write_results_csv
from pipeline.cli import main
from pipeline.core.frames import M_TO_MM

GOLDEN = Path(__file__).resolve().parent / "golden" / "eval_digests.json"

#: ``(file name, extra predict arguments)``; every method here is deterministic but for its timings.
PREDICT_RUNS = (
    ("oracle.json", ["--method", "noisy-oracle"]),
    ("oracle_noisy.json", ["--method", "noisy-oracle", "--rotation-noise", "20", "--translation-noise", "0.02",
                           "--size-noise", "0.2", "--seed", "3"]),
    ("oracle_ref.json", ["--method", "noisy-oracle", "--mode", "reference-based", "--name", "oracle-ref"]),
    ("box.json", ["--method", "depth-box"]),
    ("rel.json", ["--method", "depth-icp-relative", "--mode", "relative-rotation", "--templates", "8"]),
)

#: ``(output folder, eval arguments, result files)``.
EVAL_RUNS = (
    ("objaversepose", [], ["oracle.json", "oracle_noisy.json", "oracle_ref.json", "oracle_shape.json", "box.json",
                        "oracle.csv"]),
    ("objaversepose_oracle_size", ["--oracle-size", "--no-plots"], ["oracle.csv", "box.json"]),
    ("bop19", ["--protocol", "bop19"], ["oracle.csv", "oracle_noisy.csv"]),
    ("bop19_no_vsd", ["--protocol", "bop19", "--no-vsd", "--vsd-delta", "5", "--no-plots"], ["oracle_noisy.csv"]),
    ("relative_rotation", ["--protocol", "relative-rotation"], ["rel.json", "rel_listed.json", "rel_gappy.json"]),
)


def _fix_times(path: Path) -> None:
    """Replace the wall times ``predict`` measured with fixed ones (per image / per pair)."""
    data = json.loads(path.read_text())
    for p in data.get("predictions", []):
        p["time"] = 0.01 * (p["im_id"] + 1)
    for p in data.get("pairs", []):
        p["time"] = 0.1
    path.write_text(json.dumps(data))


def _to_csv(pred_path: Path, csv_path: Path) -> None:
    """A predictions JSON as a BOP results CSV (t in mm; the size is dropped, as BOP has none)."""
    data = json.loads(pred_path.read_text())
    write_results_csv(csv_path, [
        BopEstimate(p["scene_id"], p["im_id"], p["obj_id"], p["score"], np.asarray(p["R"]),
                    np.asarray(p["t"]) * M_TO_MM, p["time"]) for p in data["predictions"]])


def _with_shapes(dataset: Path, pred_path: Path, out_path: Path) -> None:
    """The predictions with shape points (the GT's first 128, scaled by 1.05: a known
    Chamfer error) and one prediction for an image outside the split (unmatched)."""
    ds = BopDataset(dataset)
    data = json.loads(pred_path.read_text())
    for p in data["predictions"]:
        g = ds.gt(p["scene_id"], p["im_id"])[p["inst"]]
        p["shape_points"] = (ds.shape_points(g.extra["shape_points_file"])[:128] * 1.05).tolist()
    data["predictions"].append({**data["predictions"][0], "im_id": 999})
    data["method"] = "oracle-shape"
    out_path.write_text(json.dumps(data))


def _golden_eval_set(root: Path, capsys) -> dict:
    """Benchmark → predictions → eval outputs under ``root``; ``{name: sha256}``."""
    dataset = make_dataset(root, names=("lpart", "mug", "crate"), n_views=2, resolution=(96, 72))[3]
    preds = root / "preds"
    for name, args in PREDICT_RUNS:
        assert main(["predict", "--dataset", str(dataset), "--out", str(preds / name), *args]) == 0
        _fix_times(preds / name)
    _to_csv(preds / "oracle.json", preds / "oracle.csv")
    _to_csv(preds / "oracle_noisy.json", preds / "oracle_noisy.csv")
    _with_shapes(dataset, preds / "oracle.json", preds / "oracle_shape.json")
    rel = json.loads((preds / "rel.json").read_text())
    listed = {**rel, "method": "icp-listed", "pairs": rel["pairs"][:-1]}  # the pairs given are scored
    listed.pop("pair_list")
    (preds / "rel_listed.json").write_text(json.dumps(listed))
    first = rel["pairs"][0]  # canonical list with one answer missing and one pair outside the list
    swapped = {**first, "ref_im_id": first["query_im_id"], "query_im_id": first["ref_im_id"]}
    (preds / "rel_gappy.json").write_text(json.dumps({**rel, "method": "icp-gappy", "pairs": rel["pairs"][1:] + [swapped]}))
    capsys.readouterr()
    digests = {}
    for out_name, args, files in EVAL_RUNS:
        out = root / "eval" / out_name
        rc = main(["eval", "--dataset", str(dataset), "--out", str(out), "--results",
                   *(str(preds / f) for f in files), *args])
        assert rc == 0, out_name
        printed = capsys.readouterr()
        digests[f"{out_name}/stdout.txt"] = digest(printed.out.encode(), root, True)
        digests[f"{out_name}/stderr.txt"] = digest(printed.err.encode(), root, True)
        for p in sorted(out.iterdir()):
            digests[f"{out_name}/{p.name}"] = file_digest(p, root) if p.suffix in (".json", ".png") \
                else digest(p.read_bytes(), root, True)
    return digests


def test_eval_outputs_match_golden_digests(tmp_path, capsys):
    digests = _golden_eval_set(tmp_path, capsys)
    # The set must exercise every protocol's tables, the instances files and the plots.
    for name in ("objaversepose/iou_success.csv", "objaversepose/instances_oracle-ref.json",
                 "objaversepose/iou_success.png", "bop19/bop_per_object.csv", "bop19_no_vsd/bop.csv",
                 "relative_rotation/relative_rotation.csv", "relative_rotation/rotation_cdf.png"):
        assert name in digests, name
    results = json.loads((tmp_path / "eval" / "bop19" / "results.json").read_text())
    assert 0.0 < results["oracle"]["summary"]["AR_VSD"] <= 1.0  # VSD really ran
    assert_matches_golden(digests, GOLDEN, "eval outputs")


def test_bop_scores_json_layout_without_targets():
    """The one BOP19 layout the golden set cannot reach (a split without targets): NaN
    recalls, no recall lists, the key order ``results.json`` has always had."""
    from pipeline.evaluation.results import BopScores

    nan = float("nan")
    d = BopScores(ar=nan, ar_vsd=nan, ar_mssd=nan, ar_mspd=nan, n_targets=0, adds_auc=nan).to_dict()
    assert list(d) == ["AR", "AR_VSD", "AR_MSSD", "AR_MSPD", "n_targets", "adds_auc"] and d["n_targets"] == 0
