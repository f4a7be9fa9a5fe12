"""Evaluation: predictions I/O, matching, protocols and paper-style reports.

``evaluate_objaversepose`` / ``evaluate_bop19`` / ``evaluate_relative_rotation``
(:mod:`.protocols`) score one method on a :class:`~pipeline.bop.reader.BopDataset` and
return a typed result (:mod:`.results`: :class:`ObjaversePoseResult`, :class:`BopResult`,
:class:`RelativeRotationResult`; ``to_dict()`` is the JSON ``poseforge eval`` writes);
:func:`evaluate_files` runs several result files (one row each, named by file stem);
:mod:`.report` prints and writes the tables and plots; :mod:`.references` holds the
anchor-view and relative-rotation pair rules shared with ``poseforge predict``.
"""
from .predictions import (
    Prediction,
    RelativePair,
    check_size,
    read_pairs,
    read_predictions,
    write_pairs,
    write_predictions,
)
from .protocols import PROTOCOLS, evaluate_bop19, evaluate_objaversepose, evaluate_relative_rotation
from .references import anchor_targets, anchor_views, canonical_pairs
from .report import build_tables, draw_plots, write_outputs
from .results import BopResult, EvaluationResult, ObjaversePoseResult, RelativeRotationResult
from .run import evaluate_file, evaluate_files

__all__ = [
    "Prediction", "RelativePair", "read_predictions", "write_predictions", "read_pairs", "write_pairs", "PROTOCOLS",
    "evaluate_objaversepose", "evaluate_bop19", "evaluate_relative_rotation", "build_tables", "write_outputs",
    "draw_plots", "evaluate_file", "evaluate_files", "check_size", "anchor_views", "anchor_targets",
    "canonical_pairs", "EvaluationResult", "ObjaversePoseResult", "BopResult", "RelativeRotationResult",
]
