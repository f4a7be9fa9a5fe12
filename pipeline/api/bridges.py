"""Published methods from Python: export a dataset in the layout a method reads
(:func:`export`) and bring its result files back as poseforge predictions
(:func:`import_results`), which :func:`pipeline.api.evaluate` scores. The layouts and
formats themselves are :mod:`pipeline.bridges`.

::

    from pipeline import api
    api.export("foundationpose", "dataset", "fp_export", per="scene")
    # ... run FoundationPose in its own environment ...
    api.import_results("foundationpose", "fp_export", "dataset", "fp.json")
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.errors import InputError
from .guard import refuse_reimported_script

if TYPE_CHECKING:
    from ..bop.reader import BopDataset
    from ..bridges.common import ImportReport
    from ..evaluation.predictions import Prediction

#: ``export`` formats; ``bop-method`` takes ``method`` = ``sam6d`` | ``gigapose`` | ``megapose``.
EXPORT_FORMATS = ("foundationpose", "bop-method", "omni6dpose")
#: ``import_results`` formats and the query mode their methods ran in: FoundationPose and
#: BOP CSV methods were given the model, GenPose++ and NOCS-style ones the category.
IMPORT_FORMATS = {"foundationpose": "model-based", "foundationpose-yml": "model-based", "bop-csv": "model-based",
                  "genpose": "category-level", "nocs": "category-level"}


@dataclass(frozen=True)
class ExportReport:
    """What an exporter wrote: its ``manifest`` (the JSON file it writes, see
    :mod:`pipeline.bridges`), the ``notes`` (one line each) and ``problems`` (what was
    left out, each naming its file)."""

    manifest: Mapping[str, Any]
    notes: tuple[str, ...]
    problems: tuple[str, ...]

    @classmethod
    def from_manifest(cls, manifest: Mapping[str, Any]) -> ExportReport:
        return cls(manifest, notes=tuple(manifest.get("notes", [])), problems=tuple(manifest["problems"]))

    @property
    def complete(self) -> bool:
        """Nothing was left out."""
        return not self.problems


def export(fmt: str, dataset: str | Path, out: str | Path, split: str | None = None, depth_dir: str = "depth",
           **options: Any) -> ExportReport:
    """Write the BOP dataset folder ``dataset`` under ``out`` in format ``fmt`` (one of
    :data:`EXPORT_FORMATS`); ``depth_dir``: the depth handed to the method (``depth``:
    sensor, or ``depth_gt``); ``options``: the exporter's keywords
    (:func:`~pipeline.bridges.foundationpose.export_foundationpose`: ``per``,
    ``mask_dir``, ``copy_meshes``; :func:`~pipeline.bridges.bop_method.export_bop_method`:
    ``method``, ``name``, ``copy``; :func:`~pipeline.bridges.omni6dpose.export_omni6dpose`:
    ``mask_dir``)."""
    refuse_reimported_script()
    from ..bop.reader import BopDataset

    if fmt not in EXPORT_FORMATS:
        raise InputError(f"unknown export format {fmt!r} (known: {', '.join(EXPORT_FORMATS)})")
    ds = BopDataset(dataset, split=split, depth_dir=depth_dir)
    if fmt == "foundationpose":
        from ..bridges.foundationpose import export_foundationpose

        manifest = export_foundationpose(ds, out, **options)
    elif fmt == "bop-method":
        from ..bridges.bop_method import export_bop_method

        manifest = export_bop_method(ds, out, **options)
    else:
        from ..bridges.omni6dpose import export_omni6dpose

        manifest = export_omni6dpose(ds, out, **options)
    return ExportReport.from_manifest(manifest)


@dataclass(frozen=True)
class ImportResult:
    """What :func:`import_results` wrote: the predictions JSON ``out``, its
    ``predictions`` and the importer's ``report``
    (:class:`~pipeline.bridges.common.ImportReport`: answers looked for, missing, invalid)."""

    out: Path
    predictions: list[Prediction]
    report: ImportReport


def import_results(fmt: str, source: str | Path | Sequence[str | Path], dataset: str | Path, out: str | Path,
                   split: str | None = None, method: str | None = None, poses_subdir: str | None = None,
                   frame_fix: Sequence[float] | None = None,
                   class_names: Sequence[str] | None = None) -> ImportResult:
    """Convert a method's result files ``source`` (format ``fmt``, a key of
    :data:`IMPORT_FORMATS`) on the BOP dataset ``dataset`` into the predictions JSON
    ``out`` (``method``: the name tables show). Invalid entries are in the report (each
    naming its file) and left out; the rest is written. ``poses_subdir``: FoundationPose
    exports; ``frame_fix``: 9 numbers, the signed axis permutation ``x_method = F
    x_canonical`` (GenPose++, NOCS); ``class_names``: the category of each NOCS class id."""
    refuse_reimported_script()
    from ..bop.reader import BopDataset
    from ..evaluation.predictions import write_predictions

    if fmt not in IMPORT_FORMATS:
        raise InputError(f"unknown result format {fmt!r} (known: {', '.join(IMPORT_FORMATS)})")
    if frame_fix is not None and len(frame_fix) != 9:
        raise InputError(f"frame_fix needs 9 numbers, got {len(frame_fix)}")
    ds = BopDataset(dataset, split=split)
    fix = None if frame_fix is None else [float(v) for v in frame_fix]
    preds, report = _read_results(fmt, source, ds, poses_subdir, fix, class_names)
    write_predictions(out, preds, method=method, query_mode=IMPORT_FORMATS[fmt])
    return ImportResult(Path(out), preds, report)


def _read_results(fmt: str, source: Any, ds: BopDataset, poses_subdir: str | None, frame_fix: list[float] | None,
                  class_names: Sequence[str] | None) -> tuple[list[Prediction], ImportReport]:
    """The importer of ``fmt`` on ``source``."""
    if fmt == "foundationpose":
        from ..bridges.foundationpose import import_foundationpose

        return import_foundationpose(source, ds, poses_subdir=poses_subdir)
    if fmt == "foundationpose-yml":
        from ..bridges.foundationpose import import_foundationpose_bop_yml

        return import_foundationpose_bop_yml(source, ds)
    if fmt == "bop-csv":
        from ..bridges.bop_method import import_bop_csv

        return import_bop_csv(source, ds)
    if fmt == "genpose":
        from ..bridges.genpose import import_genpose

        return import_genpose(source, ds, frame_fix=frame_fix)
    from ..bridges.nocs import import_nocs

    sources = [source] if isinstance(source, (str, Path)) else list(source)
    return import_nocs(sources, ds, class_names=None if class_names is None else list(class_names),
                       frame_fix=frame_fix)
