"""Score result files from Python: predictions JSON, relative-rotation pairs JSON or
BOP results CSV files on a BOP dataset, in one protocol, with the tables papers print.

::

    from pipeline import api
    run = api.evaluate("dataset", ["preds.json"], out="eval")
    res = run.results["noisy-oracle"]           # an ObjaversePoseResult
    print(res.summary.iou["all"].iou25, res.summary.rotation.acc_15deg)
    print(run.tables[0].text())
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.errors import InputError, PoseforgeError
from .guard import refuse_reimported_script

if TYPE_CHECKING:  # imported when a call runs (trimesh, matplotlib...)
    from ..bop.validate import ValidationReport
    from ..evaluation.report import Table
    from ..evaluation.results import EvaluationResult


@dataclass(frozen=True)
class EvalConfig:
    """How :func:`evaluate` scores. ``split``: the split folder (``None``: test, or the
    only one); ``depth_dir``: the depth folder VSD compares with (``depth`` or
    ``depth_gt`` in poseforge datasets); ``vsd``: compute VSD (BOP19 AR needs it);
    ``vsd_delta_mm``: VSD's misalignment tolerance (``None``: BOP19's,
    :data:`pipeline.metrics.vsd.VSD_DELTA_MM`); ``oracle_size``: give
    predictions without a size the GT size (their rows marked ``[GT size]``; otherwise
    they fail IoU); ``plots``: draw the PNG plots when writing."""

    split: str | None = None
    depth_dir: str = "depth"
    vsd: bool = True
    vsd_delta_mm: float | None = None
    oracle_size: bool = False
    plots: bool = True


@dataclass(frozen=True)
class EvaluationRun:
    """What :func:`evaluate` scored: ``results`` (method name → its protocol's typed
    result, :mod:`pipeline.evaluation.results`), the ``tables`` the CLI prints, the
    folder ``out`` they were written to (``None``: nothing written) and the files that
    could not be scored (``errors``: ``(path, error)``)."""

    results: dict[str, EvaluationResult]
    tables: list[Table]
    out: Path | None = None
    errors: list[tuple[Path, PoseforgeError]] = field(default_factory=list)

    def notes(self) -> dict[str, list[str]]:
        """Method name → what a reader of its rows should know (see :func:`result_notes`)."""
        return {name: notes for name, res in self.results.items() if (notes := result_notes(res))}


def evaluate(dataset: str | Path, results: Sequence[str | Path], protocol: str | None = None,
             config: EvalConfig | None = None, out: str | Path | None = None,
             on_error: Callable[[Path, PoseforgeError], None] | None = None) -> EvaluationRun:
    """Score the result files ``results`` on the BOP dataset folder ``dataset``, one row
    per file (method name: the file's ``method``, else its stem). ``protocol``:
    ``objaversepose`` | ``bop19`` | ``relative-rotation`` (``None``: chosen per file, see
    :func:`pipeline.evaluation.run.default_protocol`). With ``out``, writes
    ``results.json``, ``instances_<method>.json``, one CSV per table, ``tables.txt`` and
    the plots there (nothing is written into the dataset). A file that cannot be scored
    is in ``errors`` (and handed to ``on_error`` at once), never stopping the others;
    :class:`InputError` when none could be scored."""
    refuse_reimported_script()
    from ..bop.reader import BopDataset
    from ..evaluation.report import build_tables, write_outputs
    from ..evaluation.run import evaluate_files
    from ..metrics.vsd import VSD_DELTA_MM

    config = config or EvalConfig()
    ds = BopDataset(dataset, split=config.split, depth_dir=config.depth_dir)
    errors: list[tuple[Path, PoseforgeError]] = []

    def failed(path: Path, err: PoseforgeError) -> None:
        errors.append((path, err))
        if on_error is not None:
            on_error(path, err)

    scored = evaluate_files(ds, list(results), protocol, with_vsd=config.vsd, on_error=failed,
                            vsd_delta_mm=VSD_DELTA_MM if config.vsd_delta_mm is None else config.vsd_delta_mm,
                            oracle_size=config.oracle_size)
    if not scored:
        raise InputError(f"no result file could be scored ({len(errors)} failed)", dataset)
    tables = build_tables(scored)
    if out is not None:
        write_outputs(out, scored, tables, plots=config.plots)
    return EvaluationRun(scored, tables, None if out is None else Path(out), errors)


def result_notes(res: EvaluationResult) -> list[str]:
    """What a reader of the tables should know about one method's result (unmatched
    predictions, predictions without a size, pairs outside the canonical list)."""
    from ..evaluation.results import ObjaversePoseResult, RelativeRotationResult

    notes = []
    if isinstance(res, ObjaversePoseResult):
        if res.n_unassigned_predictions:
            notes.append(f"{res.n_unassigned_predictions} predictions matched no GT instance")
        if res.n_without_size and not res.oracle_size:
            notes.append(f"{res.n_without_size} predictions without a size failed IoU (--oracle-size gives the GT size)")
    if isinstance(res, RelativeRotationResult) and res.n_pairs_not_in_list:
        notes.append(f"{res.n_pairs_not_in_list} pairs outside the canonical pair list were not scored")
    return notes


def validate(dataset: str | Path, split: str | None = None, max_images: int | None = None) -> ValidationReport:
    """Re-read a BOP dataset independently of how it was written and check it against its
    models (``poseforge validate``: masks and depth by ray casting, every file and field;
    see :func:`pipeline.bop.validate.validate_dataset`); ``max_images``: geometric checks on
    the first N images of each scene only. ``report.ok`` when everything passes."""
    refuse_reimported_script()
    from ..bop.validate import validate_dataset

    return validate_dataset(dataset, split=split, max_images_per_scene=max_images)
