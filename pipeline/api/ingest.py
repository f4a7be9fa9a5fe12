"""Ingest from Python: mesh files, folders or a local Objaverse cache → a canonical
asset catalog (:func:`ingest`), optionally aligned to each category's reviewed exemplar.

::

    from pipeline import api
    result = api.ingest(["meshes/"], "catalog", api.IngestConfig(category="mug"))
    print(result.report.summary())

:func:`write_samples` writes the built-in sample objects (``poseforge samples``) to
ingest when there are no meshes at hand.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.errors import InputError
from .guard import refuse_reimported_script

if TYPE_CHECKING:  # imported when an ingest runs (trimesh, pymeshlab...)
    from ..assets.align import AlignReport
    from ..assets.ingest import IngestFailure, IngestOptions, IngestReport, SourceItem


def _default_options() -> IngestOptions:
    from ..assets.ingest import IngestOptions

    return IngestOptions()


@dataclass(frozen=True)
class ObjaverseSource:
    """A local Objaverse cache to ingest from: ``root`` holds ``object-paths.json.gz`` and
    ``glbs/XXX-YYY/<uid>.glb``; ``lvis``: an LVIS-style ``{category: [uid, ...]}`` file
    (categories and filter) whose categories with fewer than ``min_per_category``
    objects are dropped (``None``: ObjaversePose's 15); ``lgm``: an LGM-style csv of
    ``dir_id,uid`` rows (keep only these); ``test_categories``: the held-out split by
    category, a number (chosen deterministically from ``split_seed``) or a list of
    categories (a string: ``"3"`` or ``"mug,bowl"``); ``limit``: only the first N
    selected objects (by uid)."""

    root: str | Path
    lvis: str | Path | None = None
    lgm: str | Path | None = None
    min_per_category: int | None = None
    test_categories: int | str | Sequence[str] | None = None
    split_seed: str = "poseforge"
    limit: int | None = None


@dataclass(frozen=True)
class IngestConfig:
    """How :func:`ingest` runs. ``category``: the category of every source (enables the
    size prior); ``categories``: a file of categories by file stem (JSON ``{stem:
    category}`` such as ``samples.json``, or CSV ``stem,category[,source_up]``);
    ``objaverse``: an :class:`ObjaverseSource` to ingest too; ``options``: the per-model
    :class:`~pipeline.assets.ingest.IngestOptions` (face budget, scale, up axis,
    orientation proposer...); ``workers``: processes (``None``: the cores, or 1 with an
    orientation proposer: it loads its weights once per worker); ``align``: then give the
    ingested models the frame of their category's reviewed exemplar."""

    category: str | None = None
    categories: str | Path | None = None
    objaverse: ObjaverseSource | None = None
    options: IngestOptions = field(default_factory=_default_options)
    workers: int | None = None
    align: bool = False

    def __post_init__(self) -> None:
        if self.category and self.categories:
            raise InputError("give a category or a categories file, not both", self.categories)
        if self.workers is not None and self.workers < 1:
            raise InputError(f"workers must be at least 1, not {self.workers}")


@dataclass(frozen=True)
class IngestResult:
    """What :func:`ingest` did: the catalog's ``report``
    (:class:`~pipeline.assets.ingest.IngestReport`, failures also in ``failures.json``)
    and, with ``align``, the :class:`~pipeline.assets.align.AlignReport` (``None`` when
    nothing was aligned)."""

    catalog: Path
    report: IngestReport
    aligned: AlignReport | None = None

    @property
    def failed(self) -> bool:
        """A source or an alignment failed."""
        return bool(self.report.failures) or bool(self.aligned is not None and self.aligned.count("failed"))


def write_samples(out: str | Path) -> dict[str, dict]:
    """The built-in sample objects (textured GLBs, generated deterministically) and
    ``samples.json`` (per object its category, symmetry, size in m and true pose) written
    into ``out``; returns that index (name → entry, ``file`` relative to ``out``)."""
    refuse_reimported_script()
    from ..assets.samples import write_samples as write

    return write(out)


def ingest(sources: Sequence[str | os.PathLike], catalog: str | Path, config: IngestConfig | None = None,
           progress: Callable[[str], None] | None = None) -> IngestResult:
    """Ingest mesh files and folders (searched recursively) ``sources`` and the
    ``config.objaverse`` cache into the catalog folder ``catalog`` (created if missing).
    Re-running reuses finished records (by sha256); manual edits are never overwritten;
    a broken file is a failure in the report, never raised. ``progress``: called with one
    line per finished model (and the Objaverse selection)."""
    refuse_reimported_script()
    from ..assets.ingest import available_cores, collect_sources
    from ..assets.ingest import ingest as ingest_items

    config = config or IngestConfig()
    if not sources and config.objaverse is None:
        raise InputError("nothing to ingest: give source files/folders or an Objaverse cache")
    workers = config.workers or (1 if config.options.orient_cmd else available_cores())
    items, failures = collect_sources(sources)
    items = _with_categories(items, config)
    if config.objaverse is not None:
        chosen, missing = _objaverse_items(config.objaverse, progress)
        items += chosen
        failures += missing
    report = ingest_items(items, catalog, config.options, workers=workers, failures=failures, progress=progress)
    aligned = None
    if config.align:
        from ..assets.align import align_catalog

        ids = list(dict.fromkeys(report.added + report.reused + report.kept_manual))
        aligned = align_catalog(catalog, ids=ids, progress=progress) if ids else None
    return IngestResult(Path(catalog), report, aligned)


def _with_categories(items: list[SourceItem], config: IngestConfig) -> list[SourceItem]:
    """``items`` with ``config``'s category (or categories file: category and up axis by stem)."""
    from ..assets.ingest import SourceItem, load_category_map, load_source_up_map

    if config.category:
        return [SourceItem(it.path, category=config.category) for it in items]
    if config.categories:
        by_stem = load_category_map(config.categories)
        up_by_stem = load_source_up_map(config.categories)
        return [SourceItem(it.path, category=by_stem.get(Path(it.path).stem),
                           source_up=up_by_stem.get(Path(it.path).stem)) for it in items]
    return items


def _objaverse_items(source: ObjaverseSource, progress: Callable[[str], None] | None
                     ) -> tuple[list[SourceItem], list[IngestFailure]]:
    """The selected objects of an Objaverse cache and the listed ones missing from it."""
    from ..assets import objaverse
    from ..assets.ingest import IngestFailure

    lvis = objaverse.load_lvis_annotations(source.lvis) if source.lvis else None
    lgm = objaverse.load_lgm_list(source.lgm) if source.lgm else None
    test = source.test_categories
    if isinstance(test, str):
        test = objaverse.parse_test_categories(test)
    sel = objaverse.select_objects(
        source.root, lvis=lvis, lgm=lgm, test_categories=test, seed=source.split_seed,
        **({} if source.min_per_category is None else {"min_per_category": source.min_per_category}))
    chosen = sel.items[: source.limit] if source.limit else sel.items
    if progress is not None:
        progress(f"objaverse: {len(chosen)} objects in {len(sel.categories)} categories"
                 + (f" ({len(sel.dropped_categories)} categories under {source.min_per_category or objaverse.MIN_PER_CATEGORY} dropped)"
                    if sel.dropped_categories else "")
                 + (f"; held out: {', '.join(sel.test_categories)}" if sel.test_categories else ""))
    return list(chosen), [IngestFailure.from_dict(m) for m in sel.missing]
