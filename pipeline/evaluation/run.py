"""Evaluate result files: choose the protocol per file, convert units, collect errors."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from ..bop.reader import BopDataset
from ..bop.results import read_results_csv
from ..core.errors import InputError, PoseforgeError
from ..core.frames import M_TO_MM
from ..metrics.vsd import VSD_DELTA_MM
from .predictions import (
    Prediction,
    file_kind,
    read_pairs_file,
    read_prediction_file,
)
from .protocols import evaluate_bop19, evaluate_objaversepose, evaluate_relative_rotation
from .references import ANCHOR_MODES, anchor_targets, canonical_pairs
from .results import EvaluationResult, ObjaversePoseResult

ORACLE_SIZE_MARK = " [GT size]"


def default_protocol(ds: BopDataset, path: Path) -> str:
    """``bop19`` for a CSV on a dataset without the ObjaversePose sidecar, else
    ``objaversepose``; ``relative-rotation`` for a pairs file."""
    kind = file_kind(path)
    if kind == "pairs":
        return "relative-rotation"
    if kind == "bop_csv" and not ds.has_sidecar():
        return "bop19"
    return "objaversepose"


def evaluate_file(ds: BopDataset, path: str | Path, protocol: str | None = None, with_vsd: bool = True,
                  vsd_delta_mm: float = VSD_DELTA_MM, oracle_size: bool = False) -> tuple[str, EvaluationResult]:
    """``(method name, result)`` for one results file: the JSON's ``method`` when it names
    one (as the predictions schema documents), else the file stem. ``oracle_size``: a
    prediction without a size gets the GT's (ObjaversePose protocol); otherwise it fails.
    Predictions made in an anchor mode (``query_mode`` reference-based /
    generated-model) are scored without the anchor targets; pairs files that say
    ``"pair_list": "canonical"`` are scored on the dataset's canonical pair list."""
    path = Path(path)
    protocol = protocol or default_protocol(ds, path)
    kind = file_kind(path)
    method = path.stem
    if protocol == "relative-rotation":
        if kind != "pairs":
            raise InputError('the relative-rotation protocol needs a {"pairs": [...]} JSON file', path)
        pairs, meta = read_pairs_file(path)
        expected = canonical_pairs(ds) if meta.get("pair_list") == "canonical" else None
        return meta["method"] or method, evaluate_relative_rotation(ds, pairs, expected)
    if kind == "pairs":
        raise InputError(f"a relative-rotation pairs file cannot be scored with protocol {protocol}", path)
    if kind == "bop_csv":
        ests = read_results_csv(path)  # rotations checked and snapped there
        if protocol == "bop19":
            return method, evaluate_bop19(ds, ests, with_vsd=with_vsd, vsd_delta_mm=vsd_delta_mm)
        # A 6D pose method on the ObjaversePose protocol: no size (IoU fails unless oracle_size).
        preds = [Prediction(e.scene_id, e.im_id, e.obj_id, e.R, e.t / M_TO_MM, None, e.score, e.time) for e in ests]
        return method, evaluate_objaversepose(ds, preds, oracle_size=oracle_size)
    if protocol == "bop19":
        raise InputError("the bop19 protocol reads BOP results CSV files (scene_id,im_id,obj_id,score,R,t,time)", path)
    preds, meta = read_prediction_file(path)
    exclude = anchor_targets(ds) if meta.get("query_mode") in ANCHOR_MODES else None
    res = evaluate_objaversepose(ds, preds, oracle_size=oracle_size, exclude=exclude)
    return meta["method"] or method, replace(res, query_mode=meta.get("query_mode"), query_mode_stated=True)


def evaluate_files(ds: BopDataset, paths: list[str | Path], protocol: str | None = None, with_vsd: bool = True,
                   on_error: Callable[[Path, PoseforgeError], None] | None = None, vsd_delta_mm: float = VSD_DELTA_MM,
                   oracle_size: bool = False) -> dict[str, EvaluationResult]:
    """Results of several files, one entry per method; a broken file is reported through
    ``on_error(path, error)`` and skipped, never stopping the others. A method that got
    GT sizes (``oracle_size``) is named ``"<method> [GT size]"`` in every table."""
    out: dict[str, EvaluationResult] = {}
    for p in paths:
        try:
            name, res = evaluate_file(ds, p, protocol, with_vsd, vsd_delta_mm, oracle_size)
            if isinstance(res, ObjaversePoseResult) and res.n_sizes_from_gt:
                name += ORACLE_SIZE_MARK
        except PoseforgeError as e:
            if on_error is None:
                raise
            on_error(Path(p), e)
            continue
        base, k = name, 2
        while name in out:  # same stem in two folders
            name = f"{base}#{k}"
            k += 1
        out[name] = res
    return out
