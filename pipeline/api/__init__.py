"""poseforge as a library: the ``poseforge`` commands as typed Python calls.

::

    from pipeline import api
    api.ingest(["meshes/"], "catalog", api.IngestConfig(category="mug"))
    run = api.render_benchmark("catalog", "dataset", api.BenchmarkConfig(views=4))
    api.predict("dataset", "noisy-oracle", "preds.json")
    scores = api.evaluate("dataset", ["preds.json"], out="eval")

* :mod:`.ingest` — :func:`ingest` (meshes, folders, an Objaverse cache → catalog),
  :func:`write_samples`;
* :mod:`.render` — :func:`render_benchmark`, :func:`render_dr` (and :func:`render_dataset` for
  any :class:`~.kinds.DatasetKind`) → :class:`RenderResult`, configured by
  :mod:`.config` (:class:`JobConfig`, :class:`BenchmarkConfig`, :class:`DRConfig`);
  :mod:`.kinds` — :class:`BenchmarkKind`, :class:`DRKind`: what differs between the
  kinds of dataset;
* :mod:`.predict` — :func:`predict` (a pose method over a dataset) → :class:`PredictResult`;
* :mod:`.evaluate` — :func:`evaluate` (result files → typed results and tables) →
  :class:`EvaluationRun`, :func:`validate`;
* :mod:`.bridges` — :func:`export` / :func:`import_results` for published methods.

The CLI (:mod:`pipeline.commands`) only parses arguments into these configs, calls
them and prints. Importing this package is light: each call imports what it runs.
"""
from .bridges import ExportReport, ImportResult, export, import_results
from .config import BenchmarkConfig, DRConfig, JobConfig, RecipeConfig
from .evaluate import EvalConfig, EvaluationRun, evaluate, validate
from .ingest import IngestConfig, IngestResult, ObjaverseSource, ingest, write_samples
from .kinds import BenchmarkKind, DatasetKind, DRKind
from .predict import PredictConfig, PredictResult, predict
from .render import RenderResult, render_benchmark, render_dataset, render_dr

__all__ = [
    "ingest", "IngestConfig", "IngestResult", "ObjaverseSource", "write_samples",
    "render_benchmark", "render_dr", "render_dataset", "RenderResult", "JobConfig", "RecipeConfig", "BenchmarkConfig",
    "DRConfig", "DatasetKind", "BenchmarkKind", "DRKind",
    "predict", "PredictConfig", "PredictResult",
    "evaluate", "EvalConfig", "EvaluationRun", "validate",
    "export", "ExportReport", "import_results", "ImportResult",
]
