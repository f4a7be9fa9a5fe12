"""A small catalog for the DR tests: the benchmark fixtures' models, with ``crate``
re-written as a textured GLB (checkerboard on planar UVs, same vertices as its PLY) so
texture variants are exercised on an image texture and on plain colours."""
from __future__ import annotations

from pathlib import Path

import trimesh
from asset_fixtures import textured
from benchmark_fixtures import make_catalog

from pipeline.spec_geometry import load_canonical_mesh


def make_dr_catalog(root: Path, names=("lpart", "mug", "crate")):
    cat = make_catalog(root, names)
    if "crate" in names:
        mesh = load_canonical_mesh(str(cat.glb_path("crate"))).copy()
        cat.glb_path("crate").write_bytes(trimesh.Scene(textured(mesh)).export(file_type="glb"))
    return cat
