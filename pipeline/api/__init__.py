"""poseforge as a library: the ``poseforge`` commands as typed Python calls.

::

    from pipeline import api
    run = api.render_benchmark("catalog", "dataset", api.BenchmarkConfig(views=4))

* :mod:`.render` — :func:`render_benchmark`, :func:`render_dr` (and :func:`render` for
  any :class:`~.kinds.DatasetKind`) → :class:`RenderResult`;
* :mod:`.config` — :class:`JobConfig`, :class:`BenchmarkConfig`, :class:`DRConfig`;
* :mod:`.kinds` — :class:`BenchmarkKind`, :class:`DRKind`: what differs between the
  kinds of dataset.

The CLI (:mod:`pipeline.commands`) only parses arguments into these configs and calls
them. Importing this package is light: each call imports what it runs.
"""
from .config import BenchmarkConfig, DRConfig, JobConfig, RecipeConfig
from .kinds import BenchmarkKind, DatasetKind, DRKind
from .render import RenderResult, render, render_benchmark, render_dr

__all__ = [
    "BenchmarkConfig", "DRConfig", "JobConfig", "RecipeConfig", "BenchmarkKind", "DatasetKind", "DRKind",
    "RenderResult", "render", "render_benchmark", "render_dr",
]
