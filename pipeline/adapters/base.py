"""The loops that run a method over a dataset (image queries or relative-rotation
pairs), resumable, and the protocols a method implements."""
from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from ..bop.reader import BopDataset
from ..core.errors import InputError
from ..core.registry import Entry
from ..evaluation.predictions import (
    Prediction,
    RelativePair,
    prediction_from_dict,
    prediction_to_dict,
    write_pairs,
    write_predictions,
)
from .queries import RELATIVE_ROTATION, ImageQuery, PairQuery, iter_pair_queries, iter_queries


@dataclass(frozen=True)
class MethodEntry(Entry[type]):
    """A pose method in :data:`pipeline.adapters.REGISTRY` (a
    :class:`pipeline.core.registry.EntryRegistry`): ``name`` (what ``--method`` takes),
    ``target`` (``"pipeline.adapters.x:Class"``, a class following :class:`PoseMethod` or
    :class:`RelativeRotationMethod`) and ``summary`` as every :class:`Entry`; ``modes``:
    the query modes it runs in (first = default). The ``poseforge predict`` flags of a
    method become its constructor's keywords in :mod:`pipeline.commands.predict`."""

    modes: tuple[str, ...] = field(default=(), kw_only=True)


@runtime_checkable
class PoseMethod(Protocol):
    """A pose method poseforge can run: a context manager (load weights / start a process
    on enter, release on exit) answering one :class:`ImageQuery` at a time with
    predictions (``R (3, 3)``, ``t (3,)`` m, ``size (3,)`` m or ``None``) for the asked
    instances. ``failures``: optional list of ``{scene_id, im_id, reason}`` records."""

    name: str

    def __enter__(self): ...

    def __exit__(self, *exc): ...

    def predict(self, query: ImageQuery) -> list[Prediction]: ...


@runtime_checkable
class RelativeRotationMethod(Protocol):
    """A pairwise method: ``predict_pair(PairQuery) -> R_rel (3, 3)`` with
    ``R_query ≈ R_rel R_ref``, or ``None`` when it has no answer."""

    name: str

    def __enter__(self): ...

    def __exit__(self, *exc): ...

    def predict_pair(self, query: PairQuery) -> np.ndarray | None: ...


def _read_progress(path: Path) -> dict:
    """``key → list of records`` of items finished by an earlier, interrupted run (a torn
    last line — the run died while writing it — is ignored)."""
    done: dict = {}
    if not path.is_file():
        return done
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
            done[tuple(rec["key"])] = rec["items"]
        except (ValueError, KeyError, TypeError):
            continue
    return done


def _record_failure(method, scene_id: int, im_id: int, reason: str) -> None:
    failures = getattr(method, "failures", None)
    if isinstance(failures, list):
        failures.append({"scene_id": scene_id, "im_id": im_id, "reason": reason})
    else:
        print(f"scene {scene_id} image {im_id}: {reason}", file=sys.stderr)


def _progress_path(out_path: Path) -> Path:
    return out_path.with_name(out_path.name + ".progress.jsonl")


def run_method(
    ds: BopDataset,
    method,
    out_path: str | Path,
    method_name: str | None = None,
    progress: Callable[[int], None] | None = None,
    mode: str | None = None,
    generated_models: dict | None = None,
) -> list:
    """Run a method on every query of ``mode`` and write its results: predictions JSON
    for image modes (``method.predict(query) -> list[Prediction]``), a pairs JSON on the
    canonical pair list for ``relative-rotation`` (``method.predict_pair``). The time a
    method takes per query is recorded in each prediction's ``time`` unless it set it.
    ``mode`` defaults to the method's ``query_mode`` (else category-level).

    A query whose inputs cannot be read or whose geometry degenerates (``InputError``,
    ``ValueError``, ``LinAlgError``) is recorded in ``method.failures`` and skipped;
    it is asked again by a re-run. Resumable: each finished query is appended to ``<out>.progress.jsonl`` at once; a
    re-run after an interruption skips those, and the progress file is removed once the
    results file is written."""
    out_path = Path(out_path)
    mode = mode or getattr(method, "query_mode", None) or "category-level"
    name = method_name or getattr(method, "name", None)
    progress_path = _progress_path(out_path)
    done = _read_progress(progress_path)
    progress_path.parent.mkdir(parents=True, exist_ok=True)
    if mode == RELATIVE_ROTATION:
        return _run_pairs(ds, method, out_path, name, progress, progress_path, done)
    predictions: list[Prediction] = []
    with method, open(progress_path, "a", encoding="utf-8") as log:
        for i, query in enumerate(iter_queries(ds, mode=mode, generated_models=generated_models)):
            key = (query.scene_id, query.im_id)
            if key in done:
                try:
                    predictions.extend(prediction_from_dict(d, "resumed prediction", progress_path) for d in done[key])
                    continue
                except InputError:
                    pass  # a damaged record: ask again
            t0 = time.perf_counter()
            try:
                preds = method.predict(query)
            except (InputError, ValueError, np.linalg.LinAlgError) as e:
                # one unreadable image or degenerate geometry costs that image only
                # (a method process that died is a PoseforgeError and stops the run)
                _record_failure(method, query.scene_id, query.im_id, f"{type(e).__name__}: {e}")
                continue
            elapsed = time.perf_counter() - t0
            for p in preds:
                if p.time < 0:
                    p.time = elapsed
            predictions.extend(preds)
            log.write(json.dumps({"key": list(key), "items": [prediction_to_dict(p) for p in preds]}) + "\n")
            log.flush()
            if progress:
                progress(i + 1)
    write_predictions(out_path, predictions, method=name, query_mode=mode)
    progress_path.unlink()
    return predictions


def _run_pairs(ds, method, out_path, name, progress, progress_path, done) -> list[RelativePair]:
    pairs: list[RelativePair] = []
    times: list[float] = []
    with method, open(progress_path, "a", encoding="utf-8") as log:
        for i, pq in enumerate(iter_pair_queries(ds)):
            key = pq.key
            if key in done:
                items = done[key]
                if items:
                    pairs.append(RelativePair(pq.scene_id, pq.obj_id, pq.ref.im_id, pq.query.im_id,
                                              np.asarray(items[0]["R"], dtype=np.float64), time=float(items[0]["time"])))
                continue
            t0 = time.perf_counter()
            try:
                R = method.predict_pair(pq)
            except (InputError, ValueError, np.linalg.LinAlgError) as e:
                _record_failure(method, pq.scene_id, pq.query.im_id, f"pair with image {pq.ref.im_id}: {e}")
                continue
            elapsed = time.perf_counter() - t0
            items = []
            if R is not None:
                R = np.asarray(R, dtype=np.float64).reshape(3, 3)
                pairs.append(RelativePair(pq.scene_id, pq.obj_id, pq.ref.im_id, pq.query.im_id, R, time=elapsed))
                items = [{"R": R.tolist(), "time": elapsed}]
            times.append(elapsed)
            log.write(json.dumps({"key": list(key), "items": items}) + "\n")
            log.flush()
            if progress:
                progress(i + 1)
    write_pairs(out_path, pairs, method=name, pair_list="canonical")
    progress_path.unlink()
    return pairs
