"""Batch ingest: mesh files → canonical catalog records and model files.

:func:`ingest` is what ``poseforge ingest`` runs. For each source (a file, or an
Objaverse object with its uid, category and split) it loads the model
(:mod:`.loading`), proposes the canonical frame and symmetry
(:func:`pipeline.assets.canonicalize.propose_canonical`), decides the metric scale
(:mod:`.scale`), writes ``models/<id>/model.glb`` and ``model.ply`` (:mod:`.export`)
and then the record (``catalog.json`` rewritten atomically after each model).

Guarantees:

* **no work twice** — a source whose sha256 matches a finished record is reused
  (its model files must exist); identical files in one batch are ingested once;
* **manual edits win** — a record with any ``manual`` provenance is never rewritten by
  ingest, even when its source changed (that becomes a line in ``failures.json``);
* **one bad file never stops the batch** — every failure is one :class:`IngestFailure`,
  a ``{"file", "reason"}`` line in ``failures.json`` (rewritten after each failure), the
  exit code stays 0 unless ``strict``; a worker process that crashes outright (a
  segfault in a native reader) is isolated by retrying the unfinished items one by one;
* **no half-written record** — model files are written first, then a finished-model
  marker ``models/<id>/record.json``, then the record in ``catalog.json`` (rewritten
  atomically, at most about once a second so that large catalogs stay linear; on Ctrl-C
  at once); a resumed ingest commits finished-but-unrecorded models from their marker
  without redoing them, so even a killed ingest loses no finished model.

Models run in parallel worker processes (``workers``, default the number of cores).
Record ids are the Objaverse uid, or ``<file stem>-<first 8 hex of sha256>``; BOP
``obj_id`` s are given in sorted source order (consecutive, whatever the number of
workers) and never change once given.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.errors import InputError, OutputError, PoseforgeError, is_disk_full
from ..core.io_utils import read_json, sha256_file, write_json
from ..core.threads import limit_native_threads
from .catalog import FAILURES_FILE, Catalog, CatalogRecord
from .export import extents_and_diameter, files_version_on_disk, transform_parts, write_model_files
from .loading import DEFAULT_FACE_BUDGET, SUPPORTED_FORMATS, LoadedModel, load_model
from .scale import ScaleDecision, VerticalPrior, decide_scale, vertical_prior
from .symmetry_detect import joined_color_sampler

if TYPE_CHECKING:  # canonicalize is imported when the first model is proposed
    from .canonicalize import CanonicalProposal


@dataclass
class SourceItem:
    """One model to ingest. ``record_id``: fixed id (an Objaverse uid) or ``None`` to
    derive it from the file; ``category`` / ``split``: catalog metadata (``split`` defaults
    to ``"test"``)."""

    path: str
    record_id: str | None = None
    category: str | None = None
    split: str | None = None
    #: ``"y"`` / ``"z"``: this source's up axis, overriding the format's declaration;
    #: ``"auto"``: stability decides even where the format declares an up (a file known to
    #: be mis-authored); ``None``: the format's declaration (glTF y, Blender formats as
    #: imported; OBJ/STL/PLY/OFF declare nothing, so stability decides)
    source_up: str | None = None


@dataclass
class IngestOptions:
    """``face_budget`` / ``on_large``: see :func:`pipeline.assets.loading.load_model`;
    ``blender``: Blender binary for FBX/Draco (``None``: the bpy wheel);
    ``symmetry_tol``: symmetry tolerance (mean surface distance / diameter);
    ``use_colors``: let textures and colours break symmetries;
    ``scale_factor`` / ``size_m``: manual scale for every model of the batch;
    ``source_up``: ``"y"|"z"|"auto"|None``, see :class:`SourceItem`; ``orient_cmd``: an
    external up/forward proposer command run over JSON lines (``None``: geometry only)."""

    face_budget: int = DEFAULT_FACE_BUDGET
    on_large: str = "decimate"
    blender: str | None = None
    symmetry_tol: float = 0.01
    use_colors: bool = True
    scale_factor: float | None = None
    size_m: float | None = None
    #: default up of every source without its own ``SourceItem.source_up`` (see there)
    source_up: str | None = None
    #: external orientation proposer (``--orient-cmd``), see :mod:`pipeline.assets.orient_cmd`
    orient_cmd: str | None = None
    orient_timeout_s: float = 600.0
    #: category key → the vertical role its reviewed members show
    #: (:func:`pipeline.assets.align.reviewed_vertical_priors`, filled by :func:`ingest`);
    #: other categories take the table's (:func:`pipeline.assets.scale.vertical_prior`)
    vertical_priors: dict[str, VerticalPrior] | None = None


@dataclass(frozen=True)
class IngestFailure:
    """One source that was not ingested: ``file`` (the path as given) and the
    ``reason``; one ``{"file", "reason"}`` line of ``failures.json``."""

    file: str
    reason: str

    def to_dict(self) -> dict:
        return {"file": self.file, "reason": self.reason}

    @classmethod
    def from_dict(cls, data: dict) -> IngestFailure:
        """From a failure line (e.g. :class:`pipeline.assets.objaverse.ObjaverseSelection` ``missing``)."""
        return cls(file=str(data["file"]), reason=str(data["reason"]))


@dataclass(frozen=True)
class IngestTimings:
    """Seconds one model spent per ingest stage: ``load`` (reading, conversion,
    decimation), ``symmetry`` (symmetry detection), ``canonicalize`` (the rest of the
    proposal, an ``--orient-cmd`` included), ``export`` (scale and model files)."""

    load: float
    symmetry: float
    canonicalize: float
    export: float

    def to_dict(self) -> dict[str, float]:
        """The record's ``proposal["ingest_timings"]``."""
        return {"load": self.load, "symmetry": self.symmetry, "canonicalize": self.canonicalize,
                "export": self.export}


@dataclass(frozen=True)
class FinishedModel:
    """A model whose files and finished-model marker are on disk, ready to enter the
    catalog: ``record`` is the marker's content (a :meth:`CatalogRecord.to_dict`);
    ``timings`` are ``None`` for a model an interrupted ingest had finished."""

    record: dict
    timings: IngestTimings | None


@dataclass
class IngestReport:
    """Outcome of one :func:`ingest` call: record ids ``added`` / ``reused`` /
    ``kept_manual``, source paths of ``duplicates``, the ``failures`` (as in
    ``failures.json``), ``timings``: seconds per stage summed over the added models
    (keys of :class:`IngestTimings`), ``wall_s``: the call's wall time."""

    added: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    kept_manual: list[str] = field(default_factory=list)
    duplicates: list[str] = field(default_factory=list)
    failures: list[IngestFailure] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0

    def summary(self) -> str:
        return (f"{len(self.added)} ingested, {len(self.reused)} reused, {len(self.kept_manual)} kept (manual), "
                f"{len(self.duplicates)} duplicate(s), {len(self.failures)} failed in {self.wall_s:.1f} s")


def available_cores() -> int:
    """Cores this process may use (CPU affinity, e.g. in containers), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return os.cpu_count() or 1


# --- sources ------------------------------------------------------------------------
def collect_sources(paths: Iterable[str | os.PathLike]) -> tuple[list[SourceItem], list[IngestFailure]]:
    """Mesh files under ``paths`` (files or folders, searched recursively), sorted, plus
    failures for paths that do not exist or are not supported formats."""
    items: list[SourceItem] = []
    failures: list[IngestFailure] = []
    seen: set[str] = set()
    for given in paths:
        p = Path(given)
        if p.is_dir():
            found = sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in SUPPORTED_FORMATS
                           and not any(part.startswith(".") for part in f.relative_to(p).parts))
        elif p.is_file():
            if p.suffix.lower() not in SUPPORTED_FORMATS:
                failures.append(IngestFailure(str(p), f"unsupported format {p.suffix or '(none)'}"))
                continue
            found = [p]
        else:
            failures.append(IngestFailure(str(p), "no such file or folder"))
            continue
        for f in found:
            key = str(f.resolve())
            if key not in seen:
                seen.add(key)
                items.append(SourceItem(str(f)))
    return items, failures


@dataclass(frozen=True)
class SourceLabels:
    """What a categories file says about one source file: its ``category`` and, where
    given, its ``source_up`` (one of :data:`SOURCE_UP_CHOICES`)."""

    category: str
    source_up: str | None = None


def read_categories_file(path: str | os.PathLike) -> dict[str, SourceLabels]:
    """The labels of source files by file stem, from a JSON object ``{stem: category}`` or
    ``{stem: {"category": ..., "source_up": "y"|"z"|"auto"}}`` (so ``poseforge samples``'
    ``samples.json`` works as is), or a CSV of ``stem,category[,source_up]`` rows (an
    optional ``stem,category...`` header line and ``#`` comment lines are skipped). A
    row without a category or a bad ``source_up`` raises :class:`InputError` naming the
    file and the line (or entry)."""
    from ..core.io_utils import read_json

    path = Path(path)
    rows: list[tuple[str, str, Any, Any]] = []  # (where, stem, category, source_up) as given
    if path.suffix.lower() == ".csv":
        import csv

        try:
            with open(path, newline="", encoding="utf-8") as f:
                for lineno, row in enumerate(csv.reader(f), 1):
                    if not row or row[0].startswith("#") or (lineno == 1 and row[:2] == ["stem", "category"]):
                        continue
                    cells = [c.strip() for c in row] + ["", ""]
                    if not cells[0] or not cells[1]:
                        raise InputError(f"line {lineno}: expected 'stem,category'", path)
                    rows.append((f"line {lineno}", cells[0], cells[1], cells[2] or None))
        except OSError as e:
            raise InputError(f"cannot read: {e}", path) from None
    else:
        data = read_json(path)
        if not isinstance(data, dict):
            raise InputError("expected a JSON object {stem: category}", path)
        for stem, value in data.items():
            entry = value if isinstance(value, dict) else {"category": value}
            rows.append((f"entry {stem!r}", str(stem), entry.get("category"), entry.get("source_up")))
    out: dict[str, SourceLabels] = {}
    for where, stem, category, up in rows:
        if not isinstance(category, str) or not category:
            raise InputError(f"{where}: no category string", path)
        if up is not None and up not in SOURCE_UP_CHOICES:
            raise InputError(f"{where}: source_up must be one of {', '.join(SOURCE_UP_CHOICES)}, not {up!r}", path)
        out[stem] = SourceLabels(category, up)
    return out


def load_category_map(path: str | os.PathLike) -> dict[str, str]:
    """Categories of source files by file stem (:func:`read_categories_file`)."""
    return {stem: labels.category for stem, labels in read_categories_file(path).items()}


def load_source_up_map(path: str | os.PathLike) -> dict[str, str]:
    """Per-source up axes by file stem, for the entries of :func:`read_categories_file`
    that have one."""
    return {stem: labels.source_up for stem, labels in read_categories_file(path).items()
            if labels.source_up is not None}


def record_id_for(path: str | os.PathLike, sha256: str) -> str:
    """Stable id ``<stem>-<sha256[:8]>``; characters other than ``[A-Za-z0-9_-]`` → ``_``."""
    stem = re.sub(r"[^A-Za-z0-9_-]+", "_", Path(path).stem).strip("_") or "model"
    return f"{stem[:48]}-{sha256[:8]}"


def is_manual(record: CatalogRecord) -> bool:
    return any(v == "manual" for v in (record.provenance or {}).values())


# --- one model ----------------------------------------------------------------------
def canonical_record(
    loaded: LoadedModel, item: SourceItem, sha256: str, record_id: str, obj_id: int,
    catalog_root: Path, options: IngestOptions,
) -> tuple[CatalogRecord, IngestTimings]:
    """Canonicalize a loaded model, write its model files and return its record and the
    stage timings. Raises :class:`InputError` when canonicalization fails."""
    from .canonicalize import propose_canonical

    t0 = time.perf_counter()
    colors = joined_color_sampler(loaded.parts) if options.use_colors else None
    declared = declared_axes(loaded, item.source_up or options.source_up)
    up_prior = (options.vertical_priors or {}).get((item.category or "").strip().lower()) or vertical_prior(item.category)
    try:
        prop = propose_canonical(loaded.mesh, colors=colors, tol=options.symmetry_tol, up_prior=up_prior,
                                 **declared.as_kwargs())
        if options.orient_cmd:
            from .orient_cmd import refine_with_orient_cmd

            first = _scale_decision(loaded, prop, item, options)
            prop = refine_with_orient_cmd(prop, loaded, options, record_id=record_id, category=item.category,
                                          scale_factor=first.factor, colors=colors)
    except PoseforgeError:
        raise
    except Exception as e:  # a proposal bug must not stop the batch: it fails this file
        raise InputError(f"canonicalization failed ({type(e).__name__}: {e})", item.path) from None
    t_prop = time.perf_counter() - t0
    t_symmetry = float(prop.timings.get("symmetry", 0.0))

    t1 = time.perf_counter()
    T_rigid = np.asarray(prop.T, dtype=np.float64)
    verts_rigid = loaded.mesh.vertices @ T_rigid[:3, :3].T + T_rigid[:3, 3]
    decision = _scale_decision(loaded, prop, item, options)
    T = np.diag([decision.factor] * 3 + [1.0]) @ T_rigid
    extents, diameter = extents_and_diameter(verts_rigid * decision.factor)
    files = write_model_files(catalog_root / "models" / record_id, transform_parts(loaded.parts, T))
    timings = IngestTimings(load=loaded.timings.get("load", 0.0), symmetry=t_symmetry,
                            canonicalize=max(0.0, t_prop - t_symmetry), export=time.perf_counter() - t1)

    manual_scale = decision.method.startswith("manual")
    record = CatalogRecord(
        id=record_id, obj_id=int(obj_id), source_path=str(item.path), source_sha256=sha256,
        T_canonical=T.tolist(), size=[float(v) for v in extents], diameter=float(diameter),
        symmetry=prop.symmetry.name, category=item.category, split=item.split or "test",
        scale=decision.to_dict(),
        provenance={"pose": "auto", "symmetry": "auto", "scale": "manual" if manual_scale else "auto"},
        counts=dict(loaded.counts),
        orientation=orientation_summary(prop, declared).to_dict(),
        warnings=list(loaded.warnings) + list(prop.warnings) + list(decision.warnings),
        proposal={**prop.to_dict(), "ingest_timings": timings.to_dict(), "format": loaded.format,
                  "via_blender": loaded.via_blender, "decimated": loaded.decimated},
        files=files,
    )
    return record, timings


#: ``--source-up`` choices.
SOURCE_UP_CHOICES = ("y", "z", "auto")
#: Unit vectors of the declarable up axes (mesh coordinates as loaded).
_AXIS = {"y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
#: glTF 2.0: "the front of a glTF asset faces +Z" (coordinate system and units).
GLTF_FRONT = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class DeclaredAxes:
    """What a source declares about its axes: ``up`` / ``forward`` ``(3,)`` unit vectors
    in the file's coordinates (``None``: nothing trustworthy) and ``by``, where the
    declaration comes from (for reason texts)."""

    up: np.ndarray | None
    forward: np.ndarray | None
    by: str

    def as_kwargs(self) -> dict[str, Any]:
        """Keyword arguments ``declared_up``, ``declared_forward``, ``declared_by`` of
        :func:`pipeline.assets.canonicalize.propose_canonical`."""
        return {"declared_up": self.up, "declared_forward": self.forward, "declared_by": self.by}


def declared_axes(loaded: LoadedModel, source_up: str | None) -> DeclaredAxes:
    """The axes a loaded model declares (:meth:`DeclaredAxes.as_kwargs` are the
    keyword arguments of :func:`pipeline.assets.canonicalize.propose_canonical`).

    ``source_up`` ``"y"``/``"z"`` overrides the file (no forward: OBJ-family authoring
    conventions disagree on it); ``"auto"`` declares nothing; ``None`` takes the format's
    declaration (:attr:`LoadedModel.declared_up`) with glTF's front (+z) for formats read
    as glTF (glTF files and Blender conversions).
    """
    if source_up not in (None, *SOURCE_UP_CHOICES):
        raise InputError(f"source up must be one of {', '.join(SOURCE_UP_CHOICES)}, not {source_up!r}", loaded.path)
    if source_up == "auto":
        return DeclaredAxes(None, None, "nothing (--source-up auto)")
    if source_up is not None and source_up in _AXIS:
        return DeclaredAxes(np.array(_AXIS[source_up]), None, f"--source-up {source_up}")
    if loaded.declared_up is not None and loaded.declared_up in _AXIS:
        return DeclaredAxes(np.array(_AXIS[loaded.declared_up]), np.array(GLTF_FRONT),
                            loaded.declared_by or f"{loaded.format} format")
    return DeclaredAxes(None, None, f"nothing ({loaded.format} declares no up axis)")


@dataclass(frozen=True)
class OrientationSummary:
    """A record's ``orientation``: where up and forward come from, how sure (0-1) and
    why. ``up_source`` / ``forward_source``: ``"declared"``, ``"stability"``,
    ``"geometry"``, ``"orient-cmd"``...; ``declared_up``: the declared ``(3,)`` up in
    source coordinates, or ``None``; ``forward_method`` / ``forward_sign``: how the
    forward axis and its sign were found; ``forward_sign_guess``: the sign is a guess."""

    up_source: str
    up_confidence: float
    up_reason: str
    declared_up: list[float] | None
    declared_by: str
    forward_source: str
    forward_method: str | None
    forward_sign: str | None
    forward_confidence: float
    forward_sign_guess: bool

    def to_dict(self) -> dict[str, Any]:
        """The catalog record's ``orientation`` field (see :class:`CatalogRecord`)."""
        return {
            "up_source": self.up_source,
            "up_confidence": self.up_confidence,
            "up_reason": self.up_reason,
            "declared_up": self.declared_up,
            "declared_by": self.declared_by,
            "forward_source": self.forward_source,
            "forward_method": self.forward_method,
            "forward_sign": self.forward_sign,
            "forward_confidence": self.forward_confidence,
            "forward_sign_guess": self.forward_sign_guess,
        }


def orientation_summary(prop: CanonicalProposal, declared: DeclaredAxes) -> OrientationSummary:
    """Where up and forward of ``prop`` come from, how sure, and why."""
    sc = prop.scores
    return OrientationSummary(
        up_source=sc.get("up_origin", "stability"),
        up_confidence=float(sc.get("up_confidence", 0.0)),
        up_reason=sc.get("up_reason", ""),
        declared_up=None if declared.up is None else [float(v) for v in declared.up],
        declared_by=declared.by,
        forward_source=sc.get("forward_origin", "geometry"),
        forward_method=sc.get("forward_method"),
        forward_sign=sc.get("sign_method"),
        forward_confidence=float(sc.get("forward_confidence", 0.0)),
        forward_sign_guess=bool(sc.get("forward_sign_guess", True)),
    )


def _scale_decision(loaded: LoadedModel, prop: CanonicalProposal, item: SourceItem,
                    options: IngestOptions) -> ScaleDecision:
    """The metric scale of a proposal's canonical model (:func:`.scale.decide_scale` on
    its largest canonical extent, source units)."""
    T_rigid = np.asarray(prop.T, dtype=np.float64)
    verts_rigid = loaded.mesh.vertices @ T_rigid[:3, :3].T + T_rigid[:3, 3]
    raw_size = float(np.max(verts_rigid.max(0) - verts_rigid.min(0)))
    return decide_scale(raw_size, declared_unit=loaded.unit, category=item.category,
                        factor=options.scale_factor, size_m=options.size_m)


def process_item(item: SourceItem, sha256: str, record_id: str, catalog_root: str,
                 options: IngestOptions) -> FinishedModel:
    """Worker entry: load + canonicalize + export one model, then write the finished-model
    marker ``models/<id>/record.json`` (the record before it enters ``catalog.json``)."""
    loaded = load_model(item.path, face_budget=options.face_budget, on_large=options.on_large, blender=options.blender)
    record, timings = canonical_record(loaded, item, sha256, record_id, 0, Path(catalog_root), options)
    data = record.to_dict()
    write_json(Path(catalog_root) / "models" / record_id / FINISHED_MARKER, data)
    return FinishedModel(data, timings)


def rebuild_model_files(root: Path, record: CatalogRecord, source_path: str,
                        options: IngestOptions) -> dict[str, str]:
    """Rewrite the model files of ``record`` from its source with its own
    ``T_canonical`` (no proposal); returns the record's ``files`` field
    (``{"glb", "ply"}`` paths relative to the catalog root)."""
    loaded = load_model(source_path, face_budget=options.face_budget, on_large=options.on_large, blender=options.blender)
    return write_model_files(root / "models" / record.id, transform_parts(loaded.parts, record.T), version=record.files_version)


#: Written beside the model files once they are complete; lets a resumed ingest commit a
#: model whose files were finished but whose record had not reached ``catalog.json``.
FINISHED_MARKER = "record.json"


# --- the batch ----------------------------------------------------------------------
@dataclass
class _Task:
    item: SourceItem
    sha256: str
    record_id: str
    obj_id: int | None   # kept from a record being replaced, else given at commit
    result: FinishedModel | None = None
    error: BaseException | None = None


def ingest(
    items: list[SourceItem],
    catalog_root: str | os.PathLike,
    options: IngestOptions | None = None,
    workers: int | None = None,
    failures: list[IngestFailure] | None = None,
    progress: Callable[[str], None] | None = None,
) -> IngestReport:
    """Ingest ``items`` into the catalog at ``catalog_root`` (created if missing).

    ``workers``: processes (default :func:`available_cores`; 1 runs in this process).
    ``failures``: failure lines found before (e.g. by :func:`collect_sources`), kept in
    ``failures.json``. ``progress``: called with one line per finished model.

    Records enter ``catalog.json`` in sorted source order (models finished out of order
    wait, their files and marker already on disk), so ``obj_id`` s are deterministic and
    consecutive whatever the number of workers.
    """
    options = options or IngestOptions()
    root = Path(catalog_root)
    root.mkdir(parents=True, exist_ok=True)
    catalog = Catalog.load(root, must_exist=False)
    if options.vertical_priors is None:  # what the reviewed members of each category show
        from .align import reviewed_vertical_priors

        options = replace(options, vertical_priors=reviewed_vertical_priors(catalog))
    report = IngestReport(failures=list(failures or []))
    say = progress or (lambda line: None)
    t_start = time.perf_counter()
    # failures of earlier runs whose sources this run does not attempt again stay listed
    earlier = earlier_failures(root, {str(item.path) for item in items} | {f.file for f in report.failures})

    def save_failures() -> None:
        write_json(root / FAILURES_FILE, [f.to_dict() for f in earlier + report.failures])

    save_failures()

    def fail(path: str, reason: str) -> None:
        report.failures.append(IngestFailure(str(path), reason))
        save_failures()
        say(f"failed  {path}: {reason}")

    tasks, changed = _triage_sources(items, root, catalog, options, report, fail, say)
    if changed:
        catalog.save()
    saver = _ThrottledSave(catalog, root)
    commit_ready = _InOrderCommit(tasks, catalog, saver, report, fail, say)
    todo = [t for t in tasks if t.result is None]
    try:
        commit_ready()
        workers = max(1, int(workers or available_cores()))
        if workers == 1 or len(todo) <= 1:
            for task in todo:
                _run_here(task, root, options)
                commit_ready()
        else:
            _run_parallel(todo, root, options, min(workers, len(todo)), commit_ready)
        commit_ready()
    finally:
        saver.flush()  # also on Ctrl-C: what was committed reaches catalog.json
        if options.orient_cmd:
            from .orient_cmd import close_proposers

            close_proposers()
    report.wall_s = time.perf_counter() - t_start
    save_failures()
    return report


def earlier_failures(catalog_root: str | Path, attempted: set[str]) -> list[IngestFailure]:
    """The lines of the catalog's ``failures.json`` whose ``file`` is not in ``attempted``
    (the sources an ingest run tries again, and so reports afresh): an ingest of new
    sources into a catalog keeps listing the earlier runs' broken ones. A missing file
    is no earlier failure; an unreadable one is an :class:`InputError` naming it."""
    path = Path(catalog_root) / FAILURES_FILE
    if not path.is_file():
        return []
    lines = read_json(path)
    if not isinstance(lines, list) or not all(isinstance(x, dict) and {"file", "reason"} <= set(x) for x in lines):
        raise InputError('not a list of {"file", "reason"} lines', str(path))
    return [IngestFailure.from_dict(x) for x in lines if str(x["file"]) not in attempted]


def _triage_sources(items: list[SourceItem], root: Path, catalog: Catalog, options: IngestOptions,
                    report: IngestReport, fail: Callable[[str, str], None],
                    say: Callable[[str], None]) -> tuple[list[_Task], bool]:
    """What to do with each source, in sorted source order: unreadable (failed),
    duplicate content (listed), already in the catalog with its files (reused; category,
    split and a moved path refreshed), a manual record whose files were lost (files
    rebuilt with its frame), a manual record whose source changed (kept, failed), else a
    task (finished already when an interrupted run left its marker). Returns the tasks
    and whether a catalog record changed."""
    tasks: list[_Task] = []
    seen_sha: dict[str, str] = {}  # sha256 → the first source path with that content
    changed = False
    by_sha = {r.source_sha256: r for r in catalog.records.values()}
    for item in sorted(items, key=lambda it: str(it.path)):
        try:
            sha = sha256_file(item.path)
        except OSError as e:
            fail(item.path, f"cannot read: {e.strerror or e}")
            continue
        if sha in seen_sha:
            report.duplicates.append(item.path)
            say(f"dup     {item.path}: same content as {seen_sha[sha]}")
            continue
        seen_sha[sha] = item.path
        existing = by_sha.get(sha)
        if existing is not None and _files_exist(root, existing):
            changed |= _refresh_metadata(existing, item)
            report.reused.append(existing.id)
            continue
        if existing is not None and is_manual(existing):
            # same source, model files lost: rebuild them with the manual frame, never re-propose
            try:
                existing.files = rebuild_model_files(root, existing, item.path, options)
            except PoseforgeError as e:
                fail(item.path, f"cannot rebuild the model files of manual record {existing.id!r}: {e.problem}")
                continue
            changed = True
            report.kept_manual.append(existing.id)
            say(f"rebuilt {item.path} -> {existing.id} (manual record, model files were missing)")
            continue
        record_id = item.record_id or record_id_for(item.path, sha)
        old = catalog.records.get(record_id) or existing
        if old is not None and is_manual(old) and old.source_sha256 != sha:
            report.kept_manual.append(old.id)
            fail(item.path, f"source changed since record {old.id!r} was annotated by hand; kept the manual record "
                            "(remove it from catalog.json to re-ingest)")
            continue
        task = _Task(item, sha, old.id if old is not None else record_id, old.obj_id if old is not None else None)
        task.result = _finished_marker(root, task)
        tasks.append(task)
    return tasks, changed


class _InOrderCommit:
    """Called after each finished task: commits finished ``tasks`` into ``catalog`` in
    source order up to the first unfinished one (records, obj_ids, report lines); a
    failed mesh is a failure line, a full or unwritable catalog disk stops the ingest."""

    def __init__(self, tasks: list[_Task], catalog: Catalog, saver: _ThrottledSave, report: IngestReport,
                 fail: Callable[[str, str], None], say: Callable[[str], None]):
        self.tasks, self.catalog, self.saver, self.report = tasks, catalog, saver, report
        self.fail, self.say = fail, say
        self.committed = 0

    def __call__(self) -> None:
        tasks, report = self.tasks, self.report
        while self.committed < len(tasks) and (tasks[self.committed].result is not None
                                               or tasks[self.committed].error is not None):
            task = tasks[self.committed]
            self.committed += 1
            if task.error is not None:
                err = task.error
                if isinstance(err, OutputError) or is_disk_full(err):
                    raise err  # the catalog's disk, not this mesh: stop; a re-run resumes
                self.fail(task.item.path, err.problem if isinstance(err, PoseforgeError) else f"{type(err).__name__}: {err}")
                continue
            assert task.result is not None  # the loop condition: a result or an error
            record_dict, timings = task.result.record, task.result.timings
            record = CatalogRecord.from_dict(record_dict)
            record.obj_id = task.obj_id if task.obj_id is not None else self.catalog.next_obj_id()
            self.catalog.records[task.record_id] = record
            self.saver.committed(task.record_id)
            if timings is None:
                report.reused.append(task.record_id)
                self.say(f"resumed {task.item.path} -> {task.record_id} (finished before the interruption)")
                continue
            report.added.append(task.record_id)
            for k, v in timings.to_dict().items():
                report.timings[k] = report.timings.get(k, 0.0) + float(v)
            self.say(f"ok      {task.item.path} -> {task.record_id} ({record_dict['symmetry']})")


class _ThrottledSave:
    """Saves ``catalog.json`` after a commit unless the last save was recent.

    A save rewrites the whole catalog (seconds for thousands of records), so saving
    after every model would make a large ingest quadratic. Saves are spaced by at least
    :data:`SAVE_INTERVAL_S` and five times the last save's duration; models committed in
    between are safe on disk through their finished-model markers, which are removed
    only once a save holds their records."""

    def __init__(self, catalog: Catalog, root: Path):
        self.catalog, self.root = catalog, root
        self.pending: list[str] = []
        self.last_end, self.last_cost = -float("inf"), 0.0

    def committed(self, record_id: str) -> None:
        self.pending.append(record_id)
        if time.monotonic() - self.last_end >= max(SAVE_INTERVAL_S, 5.0 * self.last_cost):
            self.flush()

    def flush(self) -> None:
        if not self.pending:
            return
        t0 = time.monotonic()
        self.catalog.save()
        self.last_end = time.monotonic()
        self.last_cost = self.last_end - t0
        for rid in self.pending:  # the record holds it now
            (self.root / "models" / rid / FINISHED_MARKER).unlink(missing_ok=True)
        self.pending = []


#: Least seconds between two rewrites of ``catalog.json`` during an ingest.
SAVE_INTERVAL_S = 1.0


def _run_here(task: _Task, root: Path, options: IngestOptions) -> None:
    try:
        task.result = process_item(task.item, task.sha256, task.record_id, str(root), options)
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as e:
        task.error = e


def _run_parallel(todo: list[_Task], root: Path, options: IngestOptions, workers: int,
                  commit_ready: Callable[[], None]) -> None:
    """Run tasks in a process pool; after a worker crash, retry the unfinished tasks one
    per fresh single-process pool so that only the crashing file fails."""
    # fork: workers need no re-import of the caller's main module (scripts without a
    # __main__ guard work) and start at once; pipeline/ never loads bpy or GUI threads.
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    crashed: list[_Task] = []
    threads = max(1, (os.cpu_count() or 1) // workers)
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=limit_native_threads,
                                initargs=(threads, None)) as pool:
        futures = {pool.submit(process_item, t.item, t.sha256, t.record_id, str(root), options): t for t in todo}
        try:
            for fut in cf.as_completed(futures):
                task = futures[fut]
                try:
                    task.result = fut.result()
                except cf.process.BrokenProcessPool:
                    crashed.append(task)
                    continue
                except BaseException as e:
                    task.error = e
                commit_ready()
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    for task in crashed:
        with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=limit_native_threads,
                                    initargs=(threads, None)) as solo:
            fut = solo.submit(process_item, task.item, task.sha256, task.record_id, str(root), options)
            try:
                task.result = fut.result()
            except cf.process.BrokenProcessPool:
                task.error = InputError("the reader crashed (worker process died)")
            except BaseException as e:
                task.error = e
        commit_ready()


def _finished_marker(root: Path, task: _Task) -> FinishedModel | None:
    """The model (without timings) when an earlier, interrupted ingest finished it
    (marker with the same sha256 and every model file present), else ``None``."""
    marker = root / "models" / task.record_id / FINISHED_MARKER
    if not marker.is_file():
        return None
    try:
        data = read_json(marker)
        rec = CatalogRecord.from_dict(data)
    except PoseforgeError:
        return None
    if rec.source_sha256 != task.sha256 or not _files_exist(root, rec):
        return None
    return FinishedModel(data, None)


def _files_exist(root: Path, record: CatalogRecord) -> bool:
    """The record's model files are there and were written for this record (an edit
    interrupted between writing the files and the catalog leaves them disagreeing)."""
    return (bool(record.files) and all((root / rel).is_file() for rel in record.files.values())
            and files_version_on_disk(root / "models" / record.id) == int(record.files_version))


def _refresh_metadata(record: CatalogRecord, item: SourceItem) -> bool:
    """Update category / split of a reused record from the new source listing, and its
    source path if the file moved (no geometry work); manual categories stay. Returns
    whether anything changed."""
    changed = False
    prov = record.provenance or {}
    if item.category is not None and item.category != record.category and prov.get("category") != "manual":
        record.category, changed = item.category, True
    if item.split is not None and item.split != record.split:
        record.split, changed = item.split, True
    if record.source_path != str(item.path) and not Path(record.source_path).exists():
        record.source_path, changed = str(item.path), True  # the file moved
    return changed
