"""Category co-alignment: unreviewed models take the canonical frame of a reviewed exemplar.

A person reviews one model of a category (its pose provenance becomes ``manual``); the
rest of the category follows: :func:`align_catalog` registers each unreviewed member's
canonical model onto every reviewed member of its category and gives it the frame (up,
forward) and symmetry label of the nearest one, through
:func:`pipeline.assets.edits.apply_edit` with provenance ``aligned``.

Registration (:func:`register`) works on surface samples of the two canonical models,
centred on their mean and scaled to unit RMS radius (scale-normalized). Every one of the
24 rotations of the cube (:func:`cube_rotations`) starts an ICP that fits a rotation, a
translation and a per-axis stretch (bounded by :data:`MAX_STRETCH`, along the exemplar's
axes) — so a taller, slimmer bottle still fits a squat one, while laying a bottle down
cannot be stretched into standing. The cost is the symmetric Chamfer distance (mean
nearest-neighbour distance both ways, trimmed by :data:`TRIM_QUANTILE` so that parts one
instance has and the other lacks do not dominate). Poses equivalent under the exemplar's
symmetry are one pose: the confidence is the margin over the best pose that is *not*
equivalent (a bottle turned about its axis is not a rival), times a residual term.

Reruns are safe: a record aligned before is skipped while the reviewed members of its
category (ids, frames and labels: :func:`exemplars_digest`) are unchanged; ``force``
re-aligns it anyway. Manual records are never touched; records with a manual symmetry
only count as reviewed too and are left alone (not exemplars: their frame is not).
"""
from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from ..core.errors import InputError, PoseforgeError
from ..core.symmetry import Symmetry, parse_symmetry
from .catalog import Catalog, CatalogRecord
from .scale import VerticalPrior, members_vertical

#: Surface samples per model for registration.
N_ALIGN_POINTS = 800
#: Per-axis stretch the fit may apply (each axis, either way): instances of a category
#: differ in proportions, but not beyond this.
MAX_STRETCH = 1.6
#: ICP iterations (on :data:`N_COARSE_POINTS` samples) for every start, then (on all
#: samples) for the :data:`N_REFINED` best.
COARSE_ITERATIONS = 5
N_COARSE_POINTS = 250
FINE_ITERATIONS = 20
N_REFINED = 6
#: Nearest-neighbour pairs farther than this quantile are left out of each fit and of the cost.
TRIM_QUANTILE = 0.9
#: Two poses closer than this (after the exemplar's symmetries) are the same pose (deg).
SAME_POSE_DEG = 20.0
#: Residuals (relative to the RMS radius) of a good fit and of no fit at all, for the confidence.
GOOD_RESIDUAL = 0.04
BAD_RESIDUAL = 0.25
#: Relative margin over the best rival pose that counts as certain.
FULL_MARGIN = 0.35
#: Below this confidence an aligned record carries a warning.
LOW_CONFIDENCE = 0.5
#: Provenance value and warning kind of an aligned frame.
ALIGNED = "aligned"
ALIGN_WARNING = "align-low-confidence"


@cache
def _cube_rotations() -> np.ndarray:
    out = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        for signs in np.ndindex(2, 2, 2):
            R = np.zeros((3, 3))
            for row, col in enumerate(perm):
                R[row, col] = 1.0 if signs[row] == 0 else -1.0
            if np.linalg.det(R) > 0:
                out.append(R)
    group = np.array(out)
    group.setflags(write=False)
    return group


def cube_rotations() -> np.ndarray:
    """The 24 rotations of the cube ``(24, 3, 3)`` (signed permutation matrices with
    determinant +1), identity first."""
    return _cube_rotations()


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle (deg) of the rotation ``R (3, 3)``."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def angle_mod_symmetry(R_a: np.ndarray, R_b: np.ndarray, symmetry: Symmetry | str | None,
                       max_step: float = 0.02) -> float:
    """Smallest angle (deg) between two frames ``R_a, R_b (3, 3)`` (both mapping the same
    points into a canonical frame) over the symmetries of ``symmetry`` in that canonical
    frame: ``min_g angle(g R_a R_b^T)``, continuous symmetries sampled every ``max_step`` rad."""
    group = parse_symmetry(symmetry).group(max_step=max_step)
    D = np.asarray(R_a, dtype=np.float64) @ np.asarray(R_b, dtype=np.float64).T
    traces = np.einsum("gij,ji->g", group, D)
    return float(np.degrees(np.arccos(np.clip((traces.max() - 1.0) / 2.0, -1.0, 1.0))))


@dataclass(frozen=True)
class ShapeSamples:
    """Registration samples of one canonical model: ``points (n, 3)`` centred on their mean
    and divided by ``radius`` (their RMS distance to the mean, model units), ``centre (3,)``
    (model units) and a k-d tree of the points."""

    points: np.ndarray
    centre: np.ndarray
    radius: float
    tree: Any = field(repr=False, compare=False, default=None)  # scipy cKDTree of ``points``

    @classmethod
    def of_mesh(cls, mesh: trimesh.Trimesh, n: int = N_ALIGN_POINTS, seed: int = 0) -> ShapeSamples:
        """Area-weighted samples of ``mesh`` (deterministic for a ``seed``)."""
        from scipy.spatial import cKDTree

        from .symmetry_detect import sample_surface

        pts, _, _ = sample_surface(mesh, n, seed)
        centre = pts.mean(axis=0)
        radius = float(np.sqrt(((pts - centre) ** 2).sum(axis=1).mean()))
        if not radius > 0:
            raise InputError("model has no extent (all samples in one point)")
        unit = (pts - centre) / radius
        return cls(points=unit, centre=centre, radius=radius, tree=cKDTree(unit))

    def head(self, k: int) -> ShapeSamples:
        """The first ``k`` samples (a uniform subset: samples come in random order), same
        centre and radius."""
        from scipy.spatial import cKDTree

        pts = self.points[:k]
        return ShapeSamples(points=pts, centre=self.centre, radius=self.radius, tree=cKDTree(pts))

    def principal_axes(self) -> np.ndarray:
        """Rows: principal axes ``(3, 3)`` of the samples, largest spread first (a rotation)."""
        _, vecs = np.linalg.eigh(self.points.T @ self.points)
        axes = vecs[:, ::-1].T
        if np.linalg.det(axes) < 0:
            axes[2] *= -1.0
        return axes


@dataclass(frozen=True)
class Fit:
    """One registration of a model onto an exemplar: ``y ≈ stretch * (R x) + t`` for unit
    samples ``x`` of the model and ``y`` of the exemplar. ``R (3, 3)``: model canonical →
    exemplar canonical axes; ``stretch (3,)`` along the exemplar's axes; ``t (3,)`` in
    RMS radii; ``residual``: trimmed symmetric Chamfer distance in RMS radii of the exemplar."""

    R: np.ndarray
    stretch: np.ndarray
    t: np.ndarray
    residual: float


def _procrustes(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Rotation ``R (3, 3)`` minimizing ``|| (A - mean A) R^T - (B - mean B) ||`` (Kabsch)."""
    H = (A - A.mean(axis=0)).T @ (B - B.mean(axis=0))
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def _fit(x: ShapeSamples, y: ShapeSamples, R: np.ndarray, iterations: int) -> Fit:
    """ICP from rotation ``R``: nearest neighbours both ways, trimmed, then the rotation
    (Kabsch on the un-stretched targets), the per-axis stretch (least squares, bounded)
    and the translation; stops early once the rotation moves less than 0.05°. The
    residual is that of the last correspondences."""
    from scipy.spatial import cKDTree

    X, Y = x.points, y.points
    s = np.ones(3)
    t = np.zeros(3)
    residual = np.inf
    k_xy, k_yx = int(TRIM_QUANTILE * (len(X) - 1)), int(TRIM_QUANTILE * (len(Y) - 1))
    for _ in range(max(1, iterations)):
        P = (X @ R.T) * s + t
        d_xy, j = y.tree.query(P)
        d_yx, i = cKDTree(P).query(Y)
        keep_xy = d_xy <= np.partition(d_xy, k_xy)[k_xy]
        keep_yx = d_yx <= np.partition(d_yx, k_yx)[k_yx]
        residual = 0.5 * (float(d_xy[keep_xy].mean()) + float(d_yx[keep_yx].mean()))
        A = np.concatenate([X[keep_xy], X[i[keep_yx]]])
        B = np.concatenate([Y[j[keep_xy]], Y[keep_yx]])
        R_new = _procrustes(A, (B - t) / s)
        RA = A @ R_new.T
        RA_c, B_c = RA - RA.mean(axis=0), B - B.mean(axis=0)
        s = np.clip((RA_c * B_c).sum(axis=0) / np.maximum((RA_c * RA_c).sum(axis=0), 1e-12),
                    1.0 / MAX_STRETCH, MAX_STRETCH)
        t = B.mean(axis=0) - s * RA.mean(axis=0)
        moved = np.trace(R_new @ R.T) < 1.0 + 2.0 * np.cos(np.radians(0.05))
        R = R_new
        if not moved:
            break
    return Fit(R=R, stretch=s, t=t, residual=float(residual))


@dataclass(frozen=True)
class Registration:
    """The best fit of a model onto one exemplar and how sure it is.

    ``R (3, 3)``: model's current canonical axes → exemplar's canonical axes (the rotation
    the model's frame needs); ``residual`` (RMS radii); ``stretch (3,)``; ``rival``:
    residual of the best fit not equivalent to it under the exemplar's symmetry (``None``
    when every pose is equivalent, a sphere); ``confidence`` 0-1 (see :func:`confidence`)."""

    R: np.ndarray
    residual: float
    stretch: np.ndarray
    rival: float | None
    confidence: float

    def to_dict(self) -> dict:
        return {"R": np.asarray(self.R).tolist(), "residual": self.residual,
                "stretch": np.asarray(self.stretch).tolist(), "rival": self.rival, "confidence": self.confidence}


def confidence(residual: float, rival: float | None) -> float:
    """0-1: the relative margin ``(rival - residual) / rival`` over :data:`FULL_MARGIN`
    (1 without a rival), times how good the residual is (1 at :data:`GOOD_RESIDUAL`, 0 at
    :data:`BAD_RESIDUAL`)."""
    margin = 1.0 if rival is None else float(np.clip((rival - residual) / max(rival, 1e-12) / FULL_MARGIN, 0.0, 1.0))
    quality = float(np.clip((BAD_RESIDUAL - residual) / (BAD_RESIDUAL - GOOD_RESIDUAL), 0.0, 1.0))
    return margin * quality


def _same_pose(R_a: np.ndarray, R_b: np.ndarray, group: np.ndarray) -> bool:
    traces = np.einsum("gij,ji->g", group, R_a @ R_b.T)
    return bool(traces.max() >= 1.0 + 2.0 * np.cos(np.radians(SAME_POSE_DEG)))


def register(model: ShapeSamples, exemplar: ShapeSamples, symmetry: Symmetry | str | None = None) -> Registration:
    """Register ``model`` onto ``exemplar`` (both :class:`ShapeSamples` of canonical models):
    :data:`COARSE_ITERATIONS` of ICP from each of the 24 cube rotations, then
    :data:`FINE_ITERATIONS` more for the :data:`N_REFINED` best; the best fit wins and its
    best rival not equivalent under the exemplar's ``symmetry`` sets the confidence."""
    group = parse_symmetry(symmetry).group(max_step=0.1)
    # starts: the 24 turns of the model's own axes, and the 24 that put its principal
    # axes on the exemplar's (an automatic frame off by a free rotation)
    pca = exemplar.principal_axes().T @ model.principal_axes()
    starts = list(cube_rotations())
    for G in cube_rotations() @ pca:  # those not already near a turn of the model's axes
        if not any(np.trace(G @ C.T) > 1.0 + 2.0 * np.cos(np.radians(SAME_POSE_DEG)) for C in cube_rotations()):
            starts.append(G)
    small_x, small_y = model.head(N_COARSE_POINTS), exemplar.head(N_COARSE_POINTS)
    coarse = [_fit(small_x, small_y, G, COARSE_ITERATIONS) for G in starts]
    order = np.argsort([f.residual for f in coarse], kind="stable")
    # the best few *different* poses (starts that converged together are one candidate)
    chosen: list[Fit] = []
    for k in order:
        if not any(_same_pose(coarse[k].R, c.R, group) for c in chosen):
            chosen.append(coarse[k])
            if len(chosen) == N_REFINED:
                break
    refined = [_fit(model, exemplar, c.R, FINE_ITERATIONS) for c in chosen]
    fits = refined + [coarse[k] for k in order]
    best = min(refined, key=lambda f: f.residual)
    rivals = [f.residual for f in fits if not _same_pose(f.R, best.R, group)]
    rival = min(rivals) if rivals else None
    return Registration(R=best.R, residual=best.residual, stretch=best.stretch, rival=rival,
                        confidence=confidence(best.residual, rival))


# --- the catalog ------------------------------------------------------------------------
def is_exemplar(record: CatalogRecord) -> bool:
    """A reviewed member: a person set or confirmed its frame (pose provenance ``manual``)."""
    return (record.provenance or {}).get("pose") == "manual"


def is_person_reviewed(record: CatalogRecord) -> bool:
    """A person set or confirmed the frame or the symmetry: never aligned."""
    prov = record.provenance or {}
    return prov.get("pose") == "manual" or prov.get("symmetry") == "manual"


def category_key(category: str | None) -> str | None:
    """Categories compare case-insensitively."""
    return category.strip().lower() if category else None


def exemplars_by_category(records: Iterable[CatalogRecord]) -> dict[str, list[CatalogRecord]]:
    """Reviewed members (:func:`is_exemplar`) per category key, in ``obj_id`` order."""
    out: dict[str, list[CatalogRecord]] = {}
    for rec in sorted(records, key=lambda r: r.obj_id):
        key = category_key(rec.category)
        if key is not None and is_exemplar(rec):
            out.setdefault(key, []).append(rec)
    return out


def reviewed_vertical_priors(records: Iterable[CatalogRecord]) -> dict[str, VerticalPrior]:
    """Category key → the vertical role its reviewed members' canonical sizes show
    (:func:`pipeline.assets.scale.vertical_prior`), for the categories where they agree."""
    out: dict[str, VerticalPrior] = {}
    for key, members in exemplars_by_category(records).items():
        prior = members_vertical(members[0].category or key, [m.size for m in members])
        if prior is not None:
            out[key] = prior
    return out


def exemplars_digest(exemplars: Iterable[CatalogRecord]) -> str:
    """sha256 (16 hex) of the exemplars' ids, frames, labels and model-file versions: a
    record aligned under another digest is aligned again on the next run."""
    rows = [[r.id, np.round(r.T, 9).tolist(), r.symmetry, int(r.files_version)]
            for r in sorted(exemplars, key=lambda r: r.id)]
    return hashlib.sha256(json.dumps(rows).encode("utf-8")).hexdigest()[:16]


def canonical_mesh(catalog: Catalog, record: CatalogRecord) -> trimesh.Trimesh:
    """The record's canonical model (``model.glb``, parts joined; metres)."""
    from .export import load_glb_parts
    from .loading import join_parts

    glb = catalog.root / record.files.get("glb", f"models/{record.id}/model.glb")
    if not glb.is_file():
        raise InputError(f"model file of record {record.id!r} is missing (re-run ingest)", glb)
    try:
        return join_parts(load_glb_parts(glb))
    except PoseforgeError:
        raise
    except Exception as e:  # trimesh raises many types for bad files
        raise InputError(f"cannot load model ({type(e).__name__}: {e})", glb) from None


@dataclass(frozen=True)
class AlignResult:
    """What :func:`align_catalog` did with one record: ``status`` ``"aligned"``, ``"kept"``
    (aligned before under the same exemplars), ``"reviewed"`` (a person's frame or label:
    left alone), ``"no-exemplar"`` (its category has no reviewed member, or it has no
    category) or ``"failed"`` (``reason`` says why); for aligned records the chosen
    ``exemplar``, ``residual``, ``rival``, ``confidence`` and ``turn_deg`` (angle of the
    rotation applied)."""

    record_id: str
    status: str
    category: str | None = None
    exemplar: str | None = None
    residual: float | None = None
    rival: float | None = None
    confidence: float | None = None
    turn_deg: float | None = None
    reason: str = ""

    def to_dict(self) -> dict:
        return {"id": self.record_id, "status": self.status, "category": self.category, "exemplar": self.exemplar,
                "residual": self.residual, "rival": self.rival, "confidence": self.confidence,
                "turn_deg": self.turn_deg, "reason": self.reason}


@dataclass
class AlignReport:
    """Outcome of one :func:`align_catalog` call, one :class:`AlignResult` per record looked at."""

    results: list[AlignResult] = field(default_factory=list)

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.results)

    def summary(self) -> str:
        low = sum(r.status == "aligned" and (r.confidence or 0.0) < LOW_CONFIDENCE for r in self.results)
        return (f"{self.count('aligned')} aligned ({low} with low confidence), {self.count('kept')} kept, "
                f"{self.count('reviewed')} reviewed, {self.count('no-exemplar')} without exemplar, "
                f"{self.count('failed')} failed")


def best_registration(samples: ShapeSamples, exemplars: list[tuple[CatalogRecord, ShapeSamples]]
                      ) -> tuple[CatalogRecord, Registration]:
    """The nearest exemplar (least residual) and the registration onto it."""
    regs = [(rec, register(samples, ex, rec.symmetry)) for rec, ex in exemplars]
    return min(regs, key=lambda pair: pair[1].residual)


def aligned_orientation(exemplar: CatalogRecord, reg: Registration, digest: str) -> dict:
    """A record's ``orientation`` once aligned to ``exemplar`` (see :class:`Registration`)."""
    rival = "none" if reg.rival is None else f"{reg.rival:.3f}"
    return {"up_source": ALIGNED, "forward_source": ALIGNED, "up_confidence": reg.confidence,
            "forward_confidence": reg.confidence, "forward_sign_guess": False,
            "up_reason": (f"frame of reviewed exemplar {exemplar.id} (residual {reg.residual:.3f}, "
                          f"best other pose {rival}, confidence {reg.confidence:.2f})"),
            "exemplar": exemplar.id, "exemplars_digest": digest, "residual": reg.residual, "rival": reg.rival,
            "stretch": np.asarray(reg.stretch).tolist()}


def align_record(catalog_root: str | os.PathLike, record_id: str,
                 exemplars: list[tuple[CatalogRecord, ShapeSamples]], digest: str) -> AlignResult:
    """Register one record onto its category's exemplars and save the nearest one's frame
    and label through :func:`pipeline.assets.edits.apply_edit` (provenance ``aligned``)."""
    from ..core.frames import make_similarity
    from .edits import EditProvenance, apply_edit

    catalog = Catalog.load(Path(catalog_root))
    rec = catalog.get(record_id)
    samples = ShapeSamples.of_mesh(canonical_mesh(catalog, rec))
    exemplar, reg = best_registration(samples, exemplars)
    warnings: tuple[str, ...] = ()
    if reg.confidence < LOW_CONFIDENCE:
        warnings = (f"{ALIGN_WARNING}: aligned to {exemplar.id} with confidence {reg.confidence:.2f} "
                    f"(residual {reg.residual:.3f}, best other pose "
                    f"{'none' if reg.rival is None else f'{reg.rival:.3f}'}): review it",)
    provenance = EditProvenance(
        request={"align": {"exemplar": exemplar.id, "residual": reg.residual, "confidence": reg.confidence}},
        by=ALIGNED, orientation=aligned_orientation(exemplar, reg, digest), warnings=warnings,
        replaces_warnings=(ALIGN_WARNING,))
    apply_edit(catalog_root, record_id, make_similarity(reg.R), symmetry=exemplar.symmetry, provenance=provenance)
    return AlignResult(record_id, "aligned", rec.category, exemplar.id, reg.residual, reg.rival, reg.confidence,
                       rotation_angle_deg(reg.R))


def align_catalog(catalog_root: str | os.PathLike, category: str | None = None, ids: Iterable[str] | None = None,
                  force: bool = False, progress: Callable[[str], None] | None = None) -> AlignReport:
    """Align every unreviewed record (of ``category`` / among ``ids``, when given) whose
    category has reviewed members; see the module docstring. ``force``: align again
    records aligned before under the same exemplars. One record that fails (a missing or
    unreadable model) is reported and the rest go on; each aligned record is saved as it
    is done, so an interrupted run resumes where it stopped."""
    say = progress or (lambda line: None)
    catalog = Catalog.load(Path(catalog_root))
    wanted = None if ids is None else list(dict.fromkeys(ids))
    for rid in wanted or []:
        catalog.get(rid)  # an unknown id is a clear error before any work
    records = [catalog.records[rid] for rid in wanted] if wanted is not None else list(catalog)
    if category is not None:
        records = [r for r in records if category_key(r.category) == category_key(category)]
    by_category = exemplars_by_category(catalog)
    samples_cache: dict[str, list[tuple[CatalogRecord, ShapeSamples]] | InputError] = {}
    report = AlignReport()
    for rec in records:
        key = category_key(rec.category)
        if is_person_reviewed(rec):
            report.results.append(AlignResult(rec.id, "reviewed", rec.category))
            continue
        exemplars = by_category.get(key or "", [])
        if not exemplars:
            report.results.append(AlignResult(rec.id, "no-exemplar", rec.category,
                                              reason="no category" if key is None else "no reviewed member"))
            continue
        digest = exemplars_digest(exemplars)
        o = rec.orientation or {}
        if not force and (rec.provenance or {}).get("pose") == ALIGNED and o.get("exemplars_digest") == digest:
            report.results.append(AlignResult(rec.id, "kept", rec.category, o.get("exemplar"), o.get("residual"),
                                              o.get("rival"), o.get("up_confidence")))
            continue
        assert key is not None  # records without a category have no exemplars
        if key not in samples_cache:
            try:
                samples_cache[key] = [(ex, ShapeSamples.of_mesh(canonical_mesh(catalog, ex))) for ex in exemplars]
            except InputError as e:
                samples_cache[key] = e
        cached = samples_cache[key]
        if isinstance(cached, InputError):
            result = AlignResult(rec.id, "failed", rec.category, reason=f"exemplar unusable: {cached}")
        else:
            try:
                result = align_record(catalog_root, rec.id, cached, digest)
            except PoseforgeError as e:
                result = AlignResult(rec.id, "failed", rec.category, reason=str(e))
        report.results.append(result)
        if result.status == "aligned":
            say(f"aligned {rec.id} -> {result.exemplar} (residual {result.residual:.3f}, "
                f"confidence {result.confidence:.2f}, turned {result.turn_deg:.0f} deg)")
        else:
            say(f"failed  {rec.id}: {result.reason}")
    return report
