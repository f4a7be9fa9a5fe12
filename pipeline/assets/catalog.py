"""The asset catalog: ``catalog.json`` plus canonical model files per record.

Layout of a catalog folder::

    catalog.json                 # {"catalog_version": 1, "records": {id: record}}
    models_info.json             # BOP models_info (mm), keyed by obj_id
    failures.json                # [{"file": ..., "reason": ...}] of the last ingest
    models/<id>/model.glb        # textured, canonical frame, metres (rendering)
    models/<id>/model.ply        # canonical frame, millimetres (BOP evaluation)

A record (:class:`CatalogRecord`) is plain data. ``T_canonical`` maps the source
file's joined scene (glTF axes, source units) to the canonical frame in metres; it is a
similarity ``[s R | t]`` with ``s`` the metric scale factor. The canonical origin is
the centre of the model's bounding box in the canonical axes (the "box centroid", see
the README), so the box of size ``size`` centred at the origin is the model's tight
box, as the 3D IoU metric and NOCS-style methods assume. Every write is atomic, and
``catalog.json`` is rewritten after each finished model, so an interrupted ingest
leaves only whole records.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.io_utils import read_json, write_json
from ..core.symmetry import Symmetry, parse_symmetry

CATALOG_VERSION = 1
CATALOG_FILE = "catalog.json"
MODELS_INFO_FILE = "models_info.json"
FAILURES_FILE = "failures.json"


@dataclass
class CatalogRecord:
    """One canonicalized model.

    Lengths in metres. ``size``: canonical extents (x, y, z); ``diameter``: largest
    distance between two vertices; ``symmetry``: a label of :mod:`pipeline.core.symmetry`;
    ``provenance``: ``{"pose": "auto"|"manual", "symmetry": ..., "scale": ...}``;
    ``scale``: ``{"factor": s, "method": "...", ...}`` (how the metric scale was decided);
    ``counts``: vertices, faces, parts, textures; ``obj_id``: the BOP object id (1-based,
    stable once given); ``edits``: the manual edits applied (:mod:`pipeline.assets.edits`).
    """

    id: str
    obj_id: int
    source_path: str
    source_sha256: str
    T_canonical: list[list[float]]
    size: list[float]
    diameter: float
    symmetry: str = "none"
    category: str | None = None
    split: str = "test"
    scale: dict = field(default_factory=lambda: {"factor": 1.0, "method": "as-is"})
    provenance: dict = field(default_factory=lambda: {"pose": "auto", "symmetry": "auto", "scale": "auto"})
    counts: dict = field(default_factory=dict)
    #: how the canonical axes were found (:meth:`pipeline.assets.ingest.OrientationSummary.to_dict`):
    #: ``up_source`` (declared / stability / orient-cmd / manual), ``up_confidence`` (0-1),
    #: ``up_reason``, ``declared_up`` / ``declared_by``, ``forward_source``,
    #: ``forward_confidence`` (0-1), ``forward_sign_guess`` (the sign is a guess)
    orientation: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    proposal: dict = field(default_factory=dict)
    #: ``{"glb", "ply"}`` model files, relative to the catalog root
    files: dict[str, str] = field(default_factory=dict)
    #: manual edits applied, oldest first (what ``annotate_record`` was given), for audit
    edits: list = field(default_factory=list)
    #: version of the model files this record describes; the files carry it in
    #: ``models/<id>/model.version`` (written last), so files and record that disagree
    #: after an interrupted edit are detected and rebuilt, never used together
    files_version: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> CatalogRecord:
        known = set(cls.__dataclass_fields__)
        try:
            return cls(**{k: v for k, v in data.items() if k in known})
        except TypeError as e:
            raise InputError(f"malformed catalog record {data.get('id')!r}: {e}") from None

    @property
    def T(self) -> np.ndarray:
        """``T_canonical`` as a ``(4, 4) float`` array."""
        return np.asarray(self.T_canonical, dtype=np.float64)

    @property
    def symmetry_obj(self) -> Symmetry:
        """``symmetry`` parsed (:func:`pipeline.core.symmetry.parse_symmetry`)."""
        return parse_symmetry(self.symmetry)

    def models_info(self) -> dict:
        """This record's BOP ``models_info`` entry (mm)."""
        half = np.asarray(self.size, dtype=np.float64) * 1000.0 / 2.0
        info = {
            "diameter": float(self.diameter * 1000.0),
            "min_x": float(-half[0]), "min_y": float(-half[1]), "min_z": float(-half[2]),
            "size_x": float(2 * half[0]), "size_y": float(2 * half[1]), "size_z": float(2 * half[2]),
        }
        info.update(self.symmetry_obj.to_bop())
        return info


class Catalog:
    """A catalog folder. ``records`` maps id → :class:`CatalogRecord`."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.records: dict[str, CatalogRecord] = {}

    # --- paths --------------------------------------------------------------------
    def model_dir(self, record_id: str) -> Path:
        return self.root / "models" / record_id

    def glb_path(self, record_id: str) -> Path:
        return self.model_dir(record_id) / "model.glb"

    def ply_path(self, record_id: str) -> Path:
        return self.model_dir(record_id) / "model.ply"

    # --- load / save --------------------------------------------------------------
    @classmethod
    def load(cls, root: str | Path, must_exist: bool = True) -> Catalog:
        cat = cls(root)
        path = cat.root / CATALOG_FILE
        if not path.exists():
            if must_exist:
                raise InputError("no catalog.json here (run `poseforge ingest` first)", cat.root)
            return cat
        data = read_json(path)
        if not isinstance(data, dict) or data.get("catalog_version") != CATALOG_VERSION:
            raise InputError(f"unsupported catalog version {data.get('catalog_version') if isinstance(data, dict) else None!r}", path)
        for rid, rec in data.get("records", {}).items():
            try:
                cat.records[rid] = CatalogRecord.from_dict(rec)
            except InputError as e:
                raise InputError(e.problem, path) from None
        return cat

    def save(self) -> None:
        """Write ``catalog.json`` and ``models_info.json`` atomically."""
        ordered = dict(sorted(self.records.items(), key=lambda kv: kv[1].obj_id))
        write_json(self.root / CATALOG_FILE, {
            "catalog_version": CATALOG_VERSION,
            "records": {rid: r.to_dict() for rid, r in ordered.items()},
        })
        write_json(self.root / MODELS_INFO_FILE, self.models_info())

    def models_info(self) -> dict:
        return {str(r.obj_id): r.models_info() for r in sorted(self.records.values(), key=lambda r: r.obj_id)}

    # --- queries ------------------------------------------------------------------
    def __iter__(self) -> Iterator[CatalogRecord]:
        return iter(sorted(self.records.values(), key=lambda r: r.obj_id))

    def __len__(self) -> int:
        return len(self.records)

    def get(self, record_id: str) -> CatalogRecord:
        try:
            return self.records[record_id]
        except KeyError:
            raise InputError(f"no record {record_id!r} in the catalog", self.root / CATALOG_FILE) from None

    def by_sha256(self, sha: str) -> CatalogRecord | None:
        for r in self.records.values():
            if r.source_sha256 == sha:
                return r
        return None

    def next_obj_id(self) -> int:
        return 1 + max((r.obj_id for r in self.records.values()), default=0)
