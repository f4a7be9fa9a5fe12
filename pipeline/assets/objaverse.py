"""A local Objaverse cache as ingest sources, with category filters and a held-out split.

Cache layout (as ``objaverse.load_objects`` leaves it; nothing is downloaded here)::

    <root>/object-paths.json.gz     # {uid: "glbs/000-023/<uid>.glb"}
    <root>/glbs/XXX-YYY/<uid>.glb

Filters (all optional):

* an LVIS-style annotation ``{category: [uid, ...]}`` (``.json`` or ``.json.gz``) —
  gives each uid its category; uids not in it are dropped;
* an LGM-style list (csv rows ``dir_id,uid``, header optional) — keeps only its uids
  (the ObjaversePose curation is LVIS ∩ LGM);
* ``min_per_category`` — categories with fewer selected objects are dropped
  (ObjaversePose uses 15).

Held-out split by category: ``test_categories`` is a number ``N`` (the first ``N``
categories in the order of ``sha256(seed + ":" + category)``, so the choice is
deterministic, independent of listing order, and mostly stable when categories are added)
or an explicit list. Objects of held-out categories get split ``"test"``, the others
``"train"``; without ``test_categories`` every object is ``"test"`` (a benchmark catalog).
A uid listed under several categories takes the first in sorted order.
"""
from __future__ import annotations

import csv
import gzip
import hashlib
import io
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ..core.errors import InputError
from ..core.io_utils import read_json
from .ingest import SourceItem

OBJECT_PATHS_FILE = "object-paths.json.gz"
MIN_PER_CATEGORY = 15


@dataclass
class Selection:
    """Chosen objects and what was dropped. ``items``: sorted by uid;
    ``categories``: category → number of objects; ``test_categories``: held out;
    ``missing``: failure lines for uids whose GLB is not in the cache;
    ``dropped_categories``: category → count, below ``min_per_category``."""

    items: list = field(default_factory=list)
    categories: dict = field(default_factory=dict)
    test_categories: list = field(default_factory=list)
    missing: list = field(default_factory=list)
    dropped_categories: dict = field(default_factory=dict)


def load_object_paths(root: str | os.PathLike) -> dict[str, str]:
    """``{uid: relative glb path}`` of the cache at ``root``."""
    path = Path(root) / OBJECT_PATHS_FILE
    data = read_json(path)
    if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
        raise InputError("expected a JSON object {uid: path}", path)
    return data


def load_lvis_annotations(path: str | os.PathLike) -> dict[str, list[str]]:
    """``{category: [uid, ...]}`` from an LVIS-style ``.json`` / ``.json.gz`` file."""
    data = read_json(path)
    if not isinstance(data, dict) or not all(isinstance(v, list) for v in data.values()):
        raise InputError("expected a JSON object {category: [uid, ...]}", path)
    return {str(k): [str(u) for u in v] for k, v in data.items()}


def load_lgm_list(path: str | os.PathLike) -> set[str]:
    """uids of an LGM-style csv (``dir_id,uid`` rows; a header row is skipped; a single
    column of uids is accepted too)."""
    path = Path(path)
    try:
        raw = gzip.open(path, "rt", encoding="utf-8").read() if path.name.endswith(".gz") else path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError, EOFError) as e:
        raise InputError(f"cannot read: {e}", path) from None
    uids = set()
    for lineno, row in enumerate(csv.reader(io.StringIO(raw)), start=1):
        row = [c.strip() for c in row if c.strip()]
        if not row:
            continue
        if lineno == 1 and row[-1].lower() in ("uid", "uids", "id", "object_id"):
            continue
        if len(row) > 2:
            raise InputError(f"line {lineno}: expected 'dir_id,uid', got {len(row)} columns", path)
        uids.add(row[-1])
    return uids


def choose_test_categories(categories: Iterable[str], n_or_list: int | Iterable[str] | None, seed: str = "poseforge") -> list[str]:
    """Held-out categories: the first ``N`` by ``sha256(seed:category)``, or the given list
    (each must be a known category). Sorted."""
    cats = sorted(set(categories))
    if n_or_list is None:
        return []
    if isinstance(n_or_list, int):
        if n_or_list < 0 or n_or_list > len(cats):
            raise InputError(f"--test-categories {n_or_list}: there are {len(cats)} categories")
        ranked = sorted(cats, key=lambda c: hashlib.sha256(f"{seed}:{c}".encode()).hexdigest())
        return sorted(ranked[:n_or_list])
    wanted = sorted(set(n_or_list))
    unknown = [c for c in wanted if c not in cats]
    if unknown:
        raise InputError(f"--test-categories: unknown categories {', '.join(unknown)}")
    return wanted


def parse_test_categories(text: str | None) -> int | list[str] | None:
    """CLI form: ``"5"`` → 5; ``"mug,bottle"`` → ``["mug", "bottle"]``; ``None`` → ``None``."""
    if text is None:
        return None
    text = text.strip()
    if text.isdigit():
        return int(text)
    return [c.strip() for c in text.split(",") if c.strip()]


def select_objects(
    root: str | os.PathLike,
    lvis: dict[str, list[str]] | None = None,
    lgm: set[str] | None = None,
    min_per_category: int = MIN_PER_CATEGORY,
    test_categories: int | Iterable[str] | None = None,
    seed: str = "poseforge",
) -> Selection:
    """Objects of the cache at ``root`` after the filters, as :class:`SourceItem` s with
    uid ids, categories and splits. ``min_per_category`` applies only with ``lvis``."""
    root = Path(root)
    paths = load_object_paths(root)
    uids = set(paths)
    if lgm is not None:
        uids &= lgm
    category_of: dict[str, str | None] = {}
    if lvis is not None:
        for name in sorted(lvis):
            for uid in lvis[name]:
                if uid in uids and uid not in category_of:
                    category_of[uid] = name
    else:
        category_of = {u: None for u in uids}

    sel = Selection()
    for uid in sorted(category_of):
        if not (root / paths[uid]).is_file():
            sel.missing.append({"file": str(root / paths[uid]), "reason": f"uid {uid} listed in {OBJECT_PATHS_FILE} but not in the cache"})
    present = {u: c for u, c in category_of.items() if (root / paths[u]).is_file()}
    counts: dict = {}
    for c in present.values():
        if c is not None:
            counts[c] = counts.get(c, 0) + 1
    if lvis is not None:
        sel.dropped_categories = {c: n for c, n in sorted(counts.items()) if n < min_per_category}
        counts = {c: n for c, n in sorted(counts.items()) if n >= min_per_category}
        present = {u: c for u, c in present.items() if c in counts}
    sel.categories = dict(sorted(counts.items()))
    sel.test_categories = choose_test_categories(counts, test_categories, seed) if lvis is not None else []
    if test_categories is not None and lvis is None:
        raise InputError("--test-categories needs category annotations (--lvis)")
    held_out = set(sel.test_categories)
    for uid in sorted(present):
        cat = present[uid]
        split = "test" if test_categories is None or cat in held_out else "train"
        sel.items.append(SourceItem(str(root / paths[uid]), record_id=uid, category=cat, split=split))
    return sel
