"""Golden digests shared by the output-identity tests (``test_golden_outputs``,
``test_golden_eval``): sha256 of files (binary byte for byte, JSON as its data with the
run's temporary folder written ``<ROOT>``), compared with a committed JSON map,
rewritten only on request (``POSEFORGE_UPDATE_GOLDEN=1``) for an intended change."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import pytest

from pipeline.bop import schema


def digest(data: bytes, root: Path, text: bool) -> str:
    """sha256 of ``data``; text has ``root`` replaced by ``<ROOT>`` first."""
    if text:
        data = data.replace(str(root).encode(), b"<ROOT>")
    return hashlib.sha256(data).hexdigest()


#: Significant digits a JSON number keeps in a digest, and the magnitude below which it
#: reads as zero. The same data computed on another CPU differs in the last bits (numpy's
#: AVX-512 kernels of tan/sin/cos round differently: up to 7e-15 px in K, 6e-14 mm in
#: poses, measured), which is the machine, not the data.
JSON_DIGITS = 10
JSON_ZERO = 1e-9


def canonical_numbers(value: Any) -> Any:
    """``value`` (parsed JSON) with every float rounded to :data:`JSON_DIGITS` significant
    digits and magnitudes below :data:`JSON_ZERO` written 0.0."""
    if isinstance(value, float):
        return 0.0 if abs(value) < JSON_ZERO else float(f"{value:.{JSON_DIGITS}g}")
    if isinstance(value, list):
        return [canonical_numbers(v) for v in value]
    if isinstance(value, dict):
        return {k: canonical_numbers(v) for k, v in value.items()}
    return value


def file_digest(path: Path, root: Path) -> str:
    """sha256 of a written file. Binary files byte for byte; JSON as its data: ``root``
    written ``<ROOT>``, numbers through :func:`canonical_numbers`, and for ``dataset.json``
    without the environment record (:func:`~pipeline.bop.schema.dataset_data_fields`:
    library versions, platform), so a golden digest pins the data and not the machine."""
    if path.suffix != ".json":
        return digest(path.read_bytes(), root, False)
    data = json.loads(path.read_text(encoding="utf-8").replace(str(root), "<ROOT>"))
    if path.name == schema.DATASET_FILE:
        data = schema.dataset_data_fields(data)
    return digest(json.dumps(canonical_numbers(data), indent=1).encode(), root, False)


def assert_matches_golden(digests: dict, golden: Path, what: str) -> None:
    """``digests`` (``{relative path: sha256}``) equal the map in ``golden``, or, with
    ``POSEFORGE_UPDATE_GOLDEN=1``, ``golden`` is rewritten and the test skipped."""
    if os.environ.get("POSEFORGE_UPDATE_GOLDEN") == "1":
        golden.parent.mkdir(parents=True, exist_ok=True)
        golden.write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n")
        pytest.skip(f"golden digests rewritten: {golden}")
    assert golden.is_file(), f"no golden digests; record them with POSEFORGE_UPDATE_GOLDEN=1 ({golden})"
    expected = json.loads(golden.read_text())
    missing = sorted(set(expected) - set(digests))
    extra = sorted(set(digests) - set(expected))
    changed = sorted(k for k in set(expected) & set(digests) if expected[k] != digests[k])
    assert not (missing or extra or changed), (
        f"{what} differ from {golden.name}: changed {changed[:12]}, missing {missing[:8]}, new {extra[:8]}")
