"""Golden digests shared by the byte-identity tests (``test_golden_outputs``,
``test_golden_eval``): sha256 of files with the run's temporary folder written
``<ROOT>``, compared with a committed JSON map, rewritten only on request
(``POSEFORGE_UPDATE_GOLDEN=1``) for an intended change."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest


def digest(data: bytes, root: Path, text: bool) -> str:
    """sha256 of ``data``; text has ``root`` replaced by ``<ROOT>`` first."""
    if text:
        data = data.replace(str(root).encode(), b"<ROOT>")
    return hashlib.sha256(data).hexdigest()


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
