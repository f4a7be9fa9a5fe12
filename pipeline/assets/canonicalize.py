"""Automatic canonical-frame proposals: upright, forward and origin of a mesh.

The canonical frame (``pipeline/core/frames.py``): forward = +x, up = +y, origin at the
centre of the bounding box in the canonical axes. :func:`propose_canonical` finds it
from geometry alone (colours only refine the symmetry label):

* **up** — the most stable resting pose. Resting faces are the convex hull's planes
  (hull triangles clustered within 3°, so noisy or re-tessellated flat sides stay
  whole); each is scored by its tipping angle ``atan(margin / height)`` of the centre
  of mass (surface centroid) over the contact polygon, times ``0.5 + 0.5 * contact``
  where ``contact`` is the fraction of that polygon the mesh covers with flat faces
  (1 for a flat bottom, ~0 for a rim or an edge: an upside-down mug rests on its rim,
  a drill on a slanted hull plane of its back). Candidates are restricted to faces
  whose normal lies in a mirror plane found among the principal planes (a drill lies
  more stably on its side, but up lies in its left-right mirror plane), unless no such
  face stands at 10° or more (a flat wrench lies across its mid-plane mirror). Without
  any face tipping at 5° or more (round, finely tessellated bottoms) the principal axis
  nearest the best face normal is used instead.
* **forward** — the major principal axis of the surface in the horizontal plane;
  when the two horizontal moments nearly tie, the longer side of the minimum-area
  bounding rectangle. The sign comes from the third moment (skewness): the long tail
  (a mug's handle, a drill's barrel) is forward; if that axis is balanced, the sign
  of the side axis' skewness decides.
* **origin** — the bounding-box centre in the canonical axes.

No scale is applied: metric scale is decided by the ingest step.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from ..core.errors import InputError
from ..core.symmetry import Symmetry
from .scale import VerticalPrior

if TYPE_CHECKING:
    from .symmetry_detect import SurfaceSamples

#: ``colors`` accepted by :func:`propose_canonical` and :func:`~pipeline.assets.symmetry_detect.detect_symmetry`:
#: ``None`` (geometry only); an array ``(n_vertices, 3|4)`` or ``(n_faces, 3|4)`` of RGB(A)
#: (uint8 0-255 or float 0-1); a callable ``f(face_index (n,), barycentric (n, 3)) -> (n, 3)``
#: float RGB 0-1; or the string ``"auto"``: the mesh's own visuals (UV texture image or
#: vertex/face colours, see :func:`pipeline.assets.symmetry_detect.surface_color_sampler`).
ColorsLike = None | str | np.ndarray | Callable


@dataclass
class CanonicalProposal:
    """An automatic canonical frame for a mesh.

    ``T``: ``(4, 4)`` rigid transform, source (joined scene) coordinates → canonical axes,
    origin at the bounding-box centre in canonical axes; no scale.
    ``symmetry``: the proposed :class:`~pipeline.core.symmetry.Symmetry` (in canonical axes).
    ``up_source``, ``forward_source``: ``(3,)`` unit vectors in source coordinates.
    ``scores``: figures behind each decision: ``up_origin`` (``"declared"``,
    ``"stability"``, ``"orient-cmd"``), ``up_confidence`` (0-1), ``up_reason`` (text),
    ``forward_origin``, ``forward_confidence`` (0-1), ``forward_sign_guess`` (bool: the
    sign came from skewness or nothing, not from a declaration, and no turn about up makes
    it moot), ``legs`` (the legs/wheels cue, or ``None``), ``up_method``, ``tipping_deg``, ``contact``,
    ``rest_score``, ``upright_confidence`` (0-1: 1 - score of the best *different* resting
    pose / best score; 0 means a tie the symmetry does not explain), ``n_mirrors``,
    ``horizontal_moment_ratio``, ``forward_method``, ``sign_method``, ``skew_forward``,
    ``skew_side``, ``diameter`` (source units) and ``symmetry`` (per-axis distances, see
    :func:`~pipeline.assets.symmetry_detect.detect_symmetry`). ``warnings``: near-ties
    and fallbacks, one line each. ``timings``: seconds per stage (``sample``, ``upright``, ``forward``,
    ``symmetry``, ``total``).
    """

    T: np.ndarray
    symmetry: Symmetry
    up_source: np.ndarray
    forward_source: np.ndarray
    scores: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready form (for a catalog record's ``proposal`` field)."""
        return {
            "T": np.asarray(self.T).tolist(),
            "symmetry": self.symmetry.name,
            "up_source": np.asarray(self.up_source).tolist(),
            "forward_source": np.asarray(self.forward_source).tolist(),
            "scores": self.scores,
            "warnings": list(self.warnings),
            "timings": self.timings,
        }


@dataclass(frozen=True)
class RestCandidate:
    """One resting pose on the convex hull (see :func:`_rest_candidates`).

    ``normal``: ``(3,)`` outward unit normal of the resting plane, source coordinates
    (up is ``-normal``); ``tipping_deg``: tipping angle of the centre of mass over the
    contact polygon (deg); ``margin``: distance of its projection inside that polygon and
    ``height``: its height above the plane (source units); ``area``: the hull face's
    area (source units squared); ``contact``: 0-1 share of the polygon the mesh covers
    with flat faces; ``score``: ``tipping_deg * (0.5 + 0.5 * contact)`` (deg)."""

    normal: np.ndarray
    tipping_deg: float
    margin: float
    height: float
    area: float
    contact: float
    score: float


@dataclass(frozen=True)
class DeclaredStance:
    """Whether a model stands on a declared up (see :func:`declared_stance`).

    ``tipping_deg``: tipping angle over the soft-floor support (deg; negative: it
    topples); ``margin``, ``height``: source units; ``settles_deg``: tilt onto a nearby
    resting face it settles on, else ``None``; ``plausible``: it can stand that way."""

    tipping_deg: float
    margin: float
    height: float
    settles_deg: float | None
    plausible: bool

    def to_dict(self) -> dict:
        return {"tipping_deg": self.tipping_deg, "margin": self.margin, "height": self.height,
                "settles_deg": self.settles_deg, "plausible": self.plausible}


@dataclass(frozen=True)
class LeggedStance:
    """A resting pose on legs or wheels (see :func:`legged_stance`): the ``candidate``
    it stands on, ``n_contacts`` separate feet, their ``span`` (0-1 share of the
    footprint) and the surface shares of the lowest / highest height band
    (``low_band`` / ``high_band``, 0-1)."""

    candidate: RestCandidate
    n_contacts: int
    span: float
    low_band: float
    high_band: float

    def to_dict(self) -> dict:
        """The proposal's ``scores["legs"]`` (the candidate left out)."""
        return {"n_contacts": self.n_contacts, "span": self.span, "low_band": self.low_band,
                "high_band": self.high_band}


#: Up candidates: this many hull planes (largest first) are examined.
MAX_REST_CANDIDATES = 96
#: A resting face counts as flat support below this tipping angle only as a fallback.
MIN_TIPPING_DEG = 5.0
#: Horizontal principal moments closer than this ratio are treated as a tie.
MOMENT_TIE_RATIO = 1.05
#: |skewness| below this leaves an axis' sign to the other axis (or to symmetry).
MIN_SKEW = 0.02
#: A mirror plane of the principal axes contains up when their angle is below this.
MIRROR_PLANE_DEG = 3.0
#: The mirror rule applies only if a resting face in a mirror plane tips at this angle or more.
MIN_MIRROR_STAND_DEG = 10.0
#: Mesh faces within this angle (cos) of a resting plane's normal lie flat on it.
FLAT_COS = float(np.cos(np.radians(10.0)))
#: Hull triangles within this angle (cos) of a larger one join its resting face.
CLUSTER_COS = float(np.cos(np.radians(3.0)))
#: Points within this distance of a resting plane (relative to the diameter) touch it.
CONTACT_TOL = 1e-2
#: Soft floor of a declared up: hull points this close (relative to the diameter) to the
#: lowest one support the model.
DECLARED_CONTACT_TOL = 2e-2
#: A declared up is a resting pose when it tips at this angle or more, or when a resting
#: face lies within this angle of it.
MIN_DECLARED_TIPPING_DEG = 2.0
DECLARED_SETTLE_DEG = 20.0
#: A declared up snaps to a resting face this close to it (a model authored a few degrees off).
DECLARED_SNAP_DEG = 5.0
#: Legs / wheels: at least this many separate contacts, spanning this share of the
#: footprint, with flat contact below this; clustered at this distance (relative to the
#: diameter); the pose lies within this angle of the reverse of the most stable one;
#: surface share compared in the lowest / highest band of this fraction of the height.
MIN_LEGS = 3
MIN_LEGS_SPAN = 0.3
MAX_LEGS_CONTACT = 0.25
LEGS_CLUSTER_REL = 0.05
LEGS_OPPOSITE_DEG = 15.0
LEGS_BAND = 0.15
#: The declared front (glTF: +z) signs the geometric forward axis when within this angle
#: (chosen by the held-out figures, see tests/test_heldout_canonical.py).
DECLARED_FORWARD_DEG = 30.0
#: Most confidence a skewness-signed forward gets (a guess, see ``_forward_confidence``).
MAX_SKEW_SIGN_CONFIDENCE = 0.5
#: A vertical prior (:class:`~pipeline.assets.scale.VerticalPrior`) fits an up when its
#: :func:`vertical_ratio` is at least this, and the up contradicts it (the model clearly
#: lies down, or stands on edge) below :data:`VERTICAL_CONTRADICT_RATIO`; between the two
#: (a squat bottle) neither.
VERTICAL_FIT_RATIO = 0.9
VERTICAL_CONTRADICT_RATIO = 0.65
#: Confidence of an up chosen by a vertical prior over stability (a cue, like legs).
PRIOR_UP_CONFIDENCE = 0.55
#: Most confidence an up gets that overrules a declared up, or contradicts the vertical
#: prior (a usually tall category laid down): low, so the review opens it early.
LOW_UP_CONFIDENCE = 0.3


def surface_moments(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, float]:
    """Exact area-weighted moments of the surface (every triangle, no sampling).

    Returns ``centroid (3,)``, ``covariance (3, 3)`` (mesh units squared, about the
    centroid) and the area. Uses E[x x^T] over a triangle = (sum v_i v_i^T + s s^T) / 12,
    s = v_0 + v_1 + v_2.
    """
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    total = float(area.sum())
    centroid = (area[:, None] * tri.mean(axis=1)).sum(axis=0) / total
    v = tri - centroid
    s = v.sum(axis=1)
    second = np.einsum("fij,fik->fjk", v, v) + np.einsum("fj,fk->fjk", s, s)
    cov = (area[:, None, None] * second).sum(axis=0) / (12.0 * total)
    return centroid, cov, total


def surface_skewness(mesh: trimesh.Trimesh, centroid: np.ndarray,
                     directions: np.ndarray) -> np.ndarray | float:
    """Normalized third moments ``E[p^3] / E[p^2]^1.5`` of the surface along each of
    ``directions (k, 3)`` (or one ``(3,)``), ``p = d . (x - centroid)``; exact per triangle:
    E[p^3] = (sum p_i^3 + sum_{i!=j} p_i^2 p_j + p_0 p_1 p_2) / 10. Returns ``(k,)`` (or a float)."""
    D = np.asarray(directions, dtype=np.float64)
    single = D.ndim == 1
    D = D.reshape(-1, 3)
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    p = np.asarray(mesh.triangles, dtype=np.float64) @ D.T - (np.asarray(centroid) @ D.T)  # (f, 3 corners, k)
    s1 = p.sum(axis=1)
    sq = (p * p).sum(axis=1)
    cubes = (p ** 3).sum(axis=1)
    m2 = (sq + s1 * s1) / 12.0
    m3 = (cubes + (sq * s1 - cubes) + p.prod(axis=1)) / 10.0  # sq*s1 - cubes = sum_{i!=j} p_i^2 p_j
    total = area.sum()
    var = (area @ m2) / total
    out = (area @ m3) / total / np.maximum(var, 1e-300) ** 1.5
    return float(out[0]) if single else out


def _rest_candidates(hull_pts: np.ndarray, com: np.ndarray, scale: float,
                     mesh: trimesh.Trimesh) -> list[RestCandidate]:
    """Resting poses on the convex hull: for each hull plane (largest first) the contact
    polygon (hull vertices within ``CONTACT_TOL`` of the plane), the height of the
    centre of mass above it, the stability margin of its projection inside the polygon
    and the contact fraction (area of mesh faces lying flat in the plane / polygon area:
    1 for a flat bottom, ~0 for a rim, an edge or a slanted hull plane).

    Returns :class:`RestCandidate` s, largest hull face first.
    """
    from scipy.spatial import ConvexHull

    hull = ConvexHull(hull_pts)
    normals = hull.equations[:, :3]
    tri = hull_pts[hull.simplices]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    # greedy clustering of hull triangles by normal (largest first), so a flat side that
    # noise or tessellation split into tilted slivers is still one resting face
    order = np.argsort(-areas, kind="stable")
    unassigned = np.ones(len(areas), dtype=bool)
    normals_found: list[np.ndarray] = []
    areas_found: list[float] = []
    for i in order:
        if not unassigned[i]:
            continue
        members = unassigned & (normals @ normals[i] > CLUSTER_COS)
        unassigned &= ~members
        n = (normals[members] * areas[members, None]).sum(axis=0)
        normals_found.append(n / np.linalg.norm(n))
        areas_found.append(float(areas[members].sum()))
        if len(areas_found) >= 4 * MAX_REST_CANDIDATES:
            break
    group_normal, group_area = np.asarray(normals_found), np.asarray(areas_found)
    order = np.argsort(-group_area, kind="stable")[:MAX_REST_CANDIDATES]
    tol = CONTACT_TOL * scale
    face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
    face_areas = np.asarray(mesh.area_faces, dtype=np.float64)
    tri = np.asarray(mesh.triangles, dtype=np.float64)

    def flat_area(n, top):
        """Area of mesh faces lying flat in the plane ``x . n = top``."""
        aligned = np.nonzero(face_normals @ n > FLAT_COS)[0]
        low = (tri[aligned] @ n).mean(axis=1) >= top - tol
        return float(face_areas[aligned[low]].sum())

    out = []
    for g in order:
        n = group_normal[g]
        proj = hull_pts @ n
        top = proj.max()
        contact = hull_pts[proj >= top - tol]
        height = float(top - com @ n)
        b1, b2 = _plane_basis(n)
        c2 = np.column_stack([contact @ b1, contact @ b2])
        p2 = np.array([com @ b1, com @ b2])
        margin, poly_area = _margin_inside(c2, p2)
        flat_share = float(min(1.0, flat_area(n, top) / poly_area)) if poly_area > 0 else 0.0
        tipping = float(np.degrees(np.arctan2(margin, max(height, 1e-300))))
        out.append(RestCandidate(normal=n, tipping_deg=tipping, margin=margin, height=height,
                                 area=float(group_area[g]), contact=flat_share,
                                 score=tipping * (0.5 + 0.5 * flat_share)))
    return out


def declared_stance(hull_pts: np.ndarray, com: np.ndarray, up: np.ndarray, scale: float,
                    candidates: list[RestCandidate] | None = None) -> DeclaredStance:
    """Whether the model can stand with ``up (3,)`` (unit, source coordinates) up.

    The support is the set of hull points within :data:`DECLARED_CONTACT_TOL` (relative
    to the diameter ``scale``) of the lowest one along ``up`` — a soft floor, so a round
    or finely tessellated bottom (a duck's belly, a bottle's punt) still has a support
    polygon. Returns a :class:`DeclaredStance`: the tipping
    angle of the centre of mass ``com (3,)`` over that polygon (negative: it topples),
    plausible when at least :data:`MIN_DECLARED_TIPPING_DEG`, or when it settles: one of the
    resting faces ``candidates`` (:func:`_rest_candidates`) within
    :data:`DECLARED_SETTLE_DEG` of it stands at :data:`MIN_TIPPING_DEG` or more (a
    sitting teddy leans back onto its seat and feet; ``settles_deg`` is that tilt).
    """
    h = hull_pts @ up
    low = h.min()
    contact = hull_pts[h <= low + DECLARED_CONTACT_TOL * scale]
    b1, b2 = _plane_basis(up)
    margin, _ = _margin_inside(np.column_stack([contact @ b1, contact @ b2]), np.array([com @ b1, com @ b2]))
    height = float(com @ up - low)
    if len(contact) < 3 or margin == 0.0:
        margin = -float(np.min(np.linalg.norm(contact - com, axis=1))) if len(contact) else -1.0  # point/edge contact
    tipping = float(np.degrees(np.arctan2(margin, max(height, 1e-300))))
    settles = None
    if tipping < MIN_DECLARED_TIPPING_DEG:
        cos_settle = np.cos(np.radians(DECLARED_SETTLE_DEG))
        near = [c for c in candidates or [] if -c.normal @ up >= cos_settle and c.tipping_deg >= MIN_TIPPING_DEG]
        if near:
            settles = float(min(np.degrees(np.arccos(np.clip(-c.normal @ up, -1.0, 1.0))) for c in near))
    return DeclaredStance(tipping_deg=tipping, margin=float(margin), height=height, settles_deg=settles,
                          plausible=bool(tipping >= MIN_DECLARED_TIPPING_DEG or settles is not None))


def legged_stance(pool: list[RestCandidate], best: RestCandidate, points: np.ndarray, com: np.ndarray,
                  scale: float) -> LeggedStance | None:
    """The resting pose on legs or wheels, where stability alone would turn the model over.

    A table, a chair, a car is most stable upside down (on its top or roof). The cue is
    the pose opposite the most stable one (``best``'s normal reversed, within
    :data:`LEGS_OPPOSITE_DEG`), among the candidates ``pool`` (see
    :func:`_rest_candidates`): it must stand (tipping angle ≥ :data:`MIN_MIRROR_STAND_DEG`)
    on at least :data:`MIN_LEGS` separate legs (the surface samples ``points (n, 3)`` in the
    lowest :data:`LEGS_BAND` of the height, clustered at :data:`LEGS_CLUSTER_REL` of the
    diameter ``scale``: stubs of legs or wheels come apart, a rim stays one ring) that make
    little flat contact (< :data:`MAX_LEGS_CONTACT`), whose contacts span at least
    :data:`MIN_LEGS_SPAN` of the footprint, and carry the mass high: less surface in that
    lowest band than in the highest one (thin supports under a heavy top). Returns a
    :class:`LeggedStance` or ``None``.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import ConvexHull, cKDTree

    cos_opp = np.cos(np.radians(LEGS_OPPOSITE_DEG))
    for c in pool:
        n = c.normal
        if n @ -best.normal < cos_opp or c.tipping_deg < MIN_MIRROR_STAND_DEG or c.contact >= MAX_LEGS_CONTACT:
            continue
        h = points @ n  # outward: larger is lower
        top = h.max()
        height = top - h.min()
        touching = points[h >= top - max(CONTACT_TOL * scale, 0.02 * height)]
        if len(touching) < MIN_LEGS:
            continue
        # the legs are what the lowest band of the height holds: separate stubs for legs
        # and wheels, one connected ring for a rim
        band = points[h >= top - LEGS_BAND * height]
        pairs = cKDTree(band).query_pairs(LEGS_CLUSTER_REL * scale, output_type="ndarray")
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(band),) * 2)
        _, labels = connected_components(graph, directed=False)
        n_feet = int((np.bincount(labels) >= max(2, 0.02 * len(band))).sum())
        if n_feet < MIN_LEGS:
            continue
        b1, b2 = _plane_basis(n)
        try:
            foot = ConvexHull(np.column_stack([points @ b1, points @ b2])).volume
            support = ConvexHull(np.column_stack([touching @ b1, touching @ b2])).volume
        except Exception:
            continue
        span = float(support / max(foot, 1e-300))
        low = float(np.mean(h >= top - LEGS_BAND * height))
        high = float(np.mean(h <= top - (1.0 - LEGS_BAND) * height))
        if span >= MIN_LEGS_SPAN and low < high:
            return LeggedStance(candidate=c, n_contacts=n_feet, span=span, low_band=low, high_band=high)
    return None


def _up_confidence(origin: str, method: str, upright_confidence: float, declared: DeclaredStance | None) -> float:
    """0-1 confidence in the chosen up: a declared up the model stands on is strong
    evidence (0.75-1 with its tipping angle; 0.7 where it only settles onto a face near
    it); stability alone is as confident as its
    margin over the next different resting pose, halved where it overrode a declared up
    or fell back to a principal axis; a legs/wheels stance is a cue, not proof (0.6), and
    so is a category's vertical prior (:data:`PRIOR_UP_CONFIDENCE`)."""
    if origin == "declared":
        if declared is not None and declared.settles_deg is not None:
            return 0.7
        tip = declared.tipping_deg if declared is not None else 0.0
        return float(0.75 + 0.25 * np.clip(tip / 20.0, 0.0, 1.0))
    conf = 0.6 if method == "legs" else (PRIOR_UP_CONFIDENCE if method == "category-prior" else float(upright_confidence))
    if method == "principal-axis":
        conf *= 0.5
    if declared is not None:
        conf *= 0.5
    return float(np.clip(conf, 0.0, 1.0))


def _forward_confidence(method: str, ratio: float, sign_method: str, skew_x: float, skew_z: float,
                        sym: Symmetry, sign_moot: bool) -> float:
    """0-1 confidence in forward: the axis (1 under a continuous symmetry about up; a
    mirror plane 0.9; otherwise how far the horizontal moments are from a tie) times the
    sign (1 where a turn about up makes it moot, 0.9 declared, else ``|skew| / 0.3`` times
    :data:`MAX_SKEW_SIGN_CONFIDENCE`)."""
    if "y" in sym.continuous_axes:
        return 1.0
    if method == "mirror-plane":
        axis = 0.9
    elif method == "principal-axis":
        axis = float(np.clip((ratio - 1.0) / 0.5, 0.0, 1.0))
    else:
        axis = 0.5 if method == "bounding-rectangle" else 0.25
    if sign_moot:
        sign = 1.0
    elif sign_method == "declared":
        sign = 0.9
    elif sign_method == "balanced":
        sign = 0.0
    else:
        # at most even odds: on the held-out real meshes the long-tail rule picked the
        # right sign for 2 of 7 (animals and vehicles carry their bulk forward)
        sign = float(np.clip(abs(skew_x if sign_method == "skew-forward" else skew_z) / 0.3, 0.0, 1.0)) * MAX_SKEW_SIGN_CONFIDENCE
    return float(axis * sign)


def _plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane perpendicular to the unit vector ``n``."""
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    b1 = np.cross(n, helper)
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(n, b1)


def _margin_inside(poly_pts: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """Signed distance ``p (2,)`` → boundary of the convex hull of ``poly_pts (k, 2)``
    (positive inside) and that hull's area; ``(0, 0)`` for contact sets with fewer than
    3 independent points."""
    from scipy.spatial import ConvexHull

    if len(poly_pts) < 3:
        return 0.0, 0.0
    try:
        h = ConvexHull(poly_pts)
    except Exception:  # collinear contact: a line, no support area
        return 0.0, 0.0
    # equations: n.x + d <= 0 inside, n unit; in 2-D ``volume`` is the area
    return float(-(h.equations[:, :2] @ p + h.equations[:, 2]).max()), float(h.volume)


def _up_explained_by_symmetry(u: np.ndarray, sym: Symmetry, atol_deg: float = 10.0) -> bool:
    """Whether a symmetry of ``sym`` takes canonical up (+y) to ``u (3,)`` (canonical axes):
    then resting on that side is the same pose up to symmetry."""
    if sym.name == "sphere":
        return True
    ups = sym.group(max_step=0.05)[:, :, 1]  # images of +y
    return bool(np.any(ups @ u > np.cos(np.radians(atol_deg))))


def vertical_extents(hull_pts: np.ndarray, up: np.ndarray) -> tuple[float, float, float]:
    """``(height, shortest, longest)`` horizontal extent of points ``hull_pts (n, 3)`` with
    ``up (3,)`` up (the minimum-area rectangle across up; source units)."""
    height = float(np.ptp(hull_pts @ up))
    b1, b2 = _plane_basis(up)
    q = np.column_stack([hull_pts @ b1, hull_pts @ b2])
    try:
        _, ext = trimesh.bounds.oriented_bounds_2D(q)
    except Exception:  # degenerate footprint (a line): its axis-aligned extents
        ext = np.ptp(q, axis=0)
    return height, float(min(ext)), float(max(ext))


def vertical_ratio(hull_pts: np.ndarray, up: np.ndarray, role: str) -> float:
    """How ``role`` (``"tall"`` / ``"flat"``) the model is with ``up (3,)`` up: height over
    the longest horizontal extent (tall), or the shortest horizontal extent over the height
    (flat); 1 or more: it is."""
    height, short, long = vertical_extents(hull_pts, up)
    if role == "tall":
        return height / max(long, 1e-300)
    return short / max(height, 1e-300)


@dataclass
class _SurfaceFacts:
    """What every stage of :func:`propose_canonical` reads about one mesh (source units).

    ``verts (n, 3)``; ``com (3,)`` surface centroid and ``cov (3, 3)`` surface covariance
    (:func:`surface_moments`); ``evecs (3, 3)`` its principal axes (columns, smallest
    moment first); ``hull_pts (k, 3)``: convex-hull vertices (for a flat mesh, a bounded
    subset of its plane's points); ``flat``: all vertices in one plane; ``scale``: the
    diameter; ``samples``: surface samples about ``com`` (mirror tests reflect through it).
    """

    verts: np.ndarray
    com: np.ndarray
    cov: np.ndarray
    evecs: np.ndarray
    hull_pts: np.ndarray
    flat: bool
    scale: float
    samples: SurfaceSamples


def _surface_facts(mesh: trimesh.Trimesh, colors: ColorsLike) -> _SurfaceFacts:
    """Moments, hull and surface samples of ``mesh``; :class:`InputError` for meshes
    without finite, non-degenerate faces."""
    from scipy.spatial import ConvexHull

    from .symmetry_detect import SurfaceSamples, points_diameter, transformed_samples

    verts = np.asarray(mesh.vertices, dtype=np.float64)
    if len(mesh.faces) == 0 or len(verts) < 4:
        raise InputError("mesh has no triangles")
    if not np.isfinite(verts).all():
        raise InputError("mesh has non-finite (NaN/inf) vertices")
    if mesh.area <= 0:
        raise InputError("mesh has no surface area (all faces degenerate)")
    com, cov, _area = surface_moments(mesh)
    _evals, evecs = np.linalg.eigh(cov)
    flat = False
    try:
        hull_pts = verts[ConvexHull(verts).vertices]
    except Exception:  # all vertices in one plane (a decal, a sheet): it lies on that plane
        flat = True
        plane = np.unique(np.round(verts, 12), axis=0)
        hull_pts = plane[np.linspace(0, len(plane) - 1, min(len(plane), 20000)).astype(int)]
    scale = points_diameter(hull_pts)
    samples = transformed_samples(SurfaceSamples(mesh, colors=colors, diameter=scale), np.eye(3), -com)
    return _SurfaceFacts(verts, com, cov, evecs, hull_pts, flat, scale, samples)


def _principal_mirrors(facts: _SurfaceFacts, tol: float) -> tuple[list[np.ndarray], list[float]]:
    """The principal planes (through the centroid, normal a principal axis) that mirror
    the surface onto itself within ``tol``: their unit normals ``(3,)``, and every
    principal plane's mirror distance (relative to the diameter), smallest moment first."""
    mirrors, mirror_scores = [], []
    for i in range(3):
        e = facts.evecs[:, i]
        sc = facts.samples.rotation_score(np.eye(3) - 2.0 * np.outer(e, e))
        mirror_scores.append(sc.distance)
        if sc.distance < tol and sc.outliers < 0.01:
            mirrors.append(e)
    return mirrors, mirror_scores


@dataclass
class _UpChoice:
    """The up :func:`_choose_up` decided: ``up (3,)`` unit, source coordinates; ``origin``
    (``stability``, ``category-prior``, ``declared``), ``method`` and ``reason`` as in
    :class:`CanonicalProposal` ``scores``; ``best``: the resting face behind it;
    ``pool``: the resting faces it chose among, most stable first; ``legs``, ``declared``:
    the legs/wheels stance and the declared up's stance, where they were looked at."""

    up: np.ndarray
    origin: str
    method: str
    reason: str
    best: RestCandidate
    pool: list[RestCandidate]
    legs: LeggedStance | None = None
    declared: DeclaredStance | None = None


def _choose_up(mesh: trimesh.Trimesh, facts: _SurfaceFacts, mirrors: list[np.ndarray],
               declared_up: np.ndarray | None, declared_by: str, up_prior: VerticalPrior | None,
               warnings: list[str]) -> _UpChoice:
    """Up from stability (the most stable resting face, within a mirror plane where that
    leaves a stand), then legs/wheels, a principal axis where nothing stands, a
    category's vertical prior, and a declared up the model can stand on (see
    :func:`propose_canonical`); appends the warnings of each step."""
    flat, hull_pts = facts.flat, facts.hull_pts
    if flat:
        # normal of the plane, pointing where the faces (area-weighted) face: the visible side up
        n = facts.evecs[:, 0]
        facing = float(np.asarray(mesh.area_faces) @ (np.asarray(mesh.face_normals) @ n))
        n = n if facing >= 0 else -n
        candidates = [RestCandidate(normal=-n, tipping_deg=90.0, margin=0.0, height=0.0, area=float(mesh.area),
                                    contact=1.0, score=90.0)]
        warnings.append("flat mesh (all vertices in one plane): up is the plane normal on the side the faces face")
    else:
        candidates = _rest_candidates(hull_pts, facts.com, facts.scale, mesh)
    in_mirror = [c for c in candidates
                 if any(abs(c.normal @ m) < np.sin(np.radians(MIRROR_PLANE_DEG)) for m in mirrors)]
    # the mirror rule only where it leaves a real stand (a flat wrench's mirror plane is
    # its mid-plane: it lies flat, across its mirror)
    pool = in_mirror if in_mirror and max(c.tipping_deg for c in in_mirror) >= MIN_MIRROR_STAND_DEG else candidates
    pool = sorted(pool, key=lambda c: (-round(c.score, 6), -c.area))
    best = pool[0]
    choice = _UpChoice(-best.normal, "stability", "resting-face",
                       f"most stable resting face (tipping angle {best.tipping_deg:.1f} deg, contact {best.contact:.2f})",
                       best, pool)
    if not flat:
        legs = legged_stance(pool, best, facts.samples.points + facts.com, facts.com, facts.scale)
        if legs is not None:
            choice.legs, choice.best, choice.up, choice.method = legs, legs.candidate, -legs.candidate.normal, "legs"
            choice.reason = (f"stands on {legs.n_contacts} separate feet/wheels spanning {legs.span:.0%} of its "
                             f"footprint (more stable upside down, but its mass is high above thin supports)")
    if choice.best.tipping_deg < MIN_TIPPING_DEG:
        tip = choice.best.tipping_deg
        k = int(np.argmax(np.abs(facts.evecs.T @ choice.up)))
        choice.up = facts.evecs[:, k] * np.sign(facts.evecs[:, k] @ choice.up)
        choice.method = "principal-axis"
        choice.reason = f"principal axis nearest the best resting face (no flat resting face: tipping {tip:.1f} deg)"
        warnings.append(f"no flat resting face (best tipping angle {tip:.1f} deg): up from the principal axis nearest it")
    if up_prior is not None and declared_up is None and not flat and choice.method != "legs" \
            and vertical_ratio(hull_pts, choice.up, up_prior.role) < VERTICAL_CONTRADICT_RATIO:
        _fit_vertical_prior(choice, hull_pts, up_prior)
    if declared_up is not None:
        _weigh_declared_up(choice, facts, candidates, declared_up, declared_by, warnings)
    return choice


def _fit_vertical_prior(choice: _UpChoice, hull_pts: np.ndarray, up_prior: VerticalPrior) -> None:
    """The category says which side is up: the most stable resting face of
    ``choice.pool`` that fits it (if any) becomes the up."""
    fitting = [c for c in choice.pool if c.tipping_deg >= MIN_DECLARED_TIPPING_DEG
               and vertical_ratio(hull_pts, -c.normal, up_prior.role) >= VERTICAL_FIT_RATIO]
    if not fitting:
        return
    best = max(fitting, key=lambda c: (round(c.score, 6), c.area))
    choice.best, choice.up, choice.origin, choice.method = best, -best.normal, "category-prior", "category-prior"
    choice.reason = (f"{up_prior.by}: usually {up_prior.role}; its most stable {up_prior.role} resting face "
                     f"(tipping angle {best.tipping_deg:.1f} deg; {choice.pool[0].tipping_deg:.1f} deg lying "
                     f"{'down' if up_prior.role == 'tall' else 'on edge'})")


def _weigh_declared_up(choice: _UpChoice, facts: _SurfaceFacts, candidates: list[RestCandidate],
                       declared_up: np.ndarray, declared_by: str, warnings: list[str]) -> None:
    """The author's up ``declared_up (3,)`` wins where the model can stand on it (or
    nothing stands better), snapped to the resting face it lies on; else stability's up
    stays, with a warning."""
    flat = facts.flat
    d_up = np.asarray(declared_up, dtype=np.float64).reshape(3)
    d_up = d_up / np.linalg.norm(d_up)
    declared = declared_stance(facts.hull_pts, facts.com, d_up, facts.scale, None if flat else candidates)
    choice.declared = declared
    if flat or declared.plausible or (choice.pool[0].tipping_deg < MIN_TIPPING_DEG and choice.method != "legs"):
        choice.up, choice.origin, choice.method = d_up, "declared", "declared"
        snap = [c for c in candidates if c.tipping_deg >= MIN_TIPPING_DEG
                and -c.normal @ d_up >= np.cos(np.radians(DECLARED_SNAP_DEG))] if not flat else []
        if snap:  # it rests on that face: its normal is the physical up
            choice.up = -max(snap, key=lambda c: float(-c.normal @ d_up)).normal
        choice.reason = (f"declared by {declared_by}; it stands on that side "
                         + (f"(tipping angle {declared.tipping_deg:.1f} deg)" if declared.settles_deg is None
                            else f"(leaning {declared.settles_deg:.0f} deg onto a resting face)"))
    else:
        choice.reason = (f"declared up ({declared_by}) would topple (tipping angle {declared.tipping_deg:.1f} deg): "
                         + choice.reason)
        warnings.append(f"declared up ({declared_by}) is not a resting pose (tipping angle "
                        f"{declared.tipping_deg:.1f} deg): up from stability instead")


@dataclass
class _ForwardChoice:
    """Forward and the frame it completes: ``x``, ``z (3,)`` unit (forward, side; source
    coordinates); ``R (3, 3)`` source → canonical axes (rows x, up, z) and ``T (4, 4)``
    with the bounding-box centre as origin; ``ratio``: major / minor horizontal moment;
    ``method``, ``sign_method`` as in :class:`CanonicalProposal` ``scores``; ``skew_x``,
    ``skew_z``: surface skewness along the final forward and side axes."""

    x: np.ndarray
    z: np.ndarray
    R: np.ndarray
    T: np.ndarray
    ratio: float
    method: str
    sign_method: str
    skew_x: float
    skew_z: float


def _forward_axis(mesh: trimesh.Trimesh, facts: _SurfaceFacts, up: np.ndarray,
                  mirrors: list[np.ndarray]) -> tuple[np.ndarray, str, float]:
    """The forward axis (unsigned, horizontal, unit ``(3,)``), its method and the
    horizontal moment ratio: a single left-right mirror plane, else the major horizontal
    principal axis, else (moments tie) the longer side of the minimum-area bounding
    rectangle, else the rectangle side with more skewness."""
    b1, b2 = _plane_basis(up)
    P = np.column_stack([b1, b2])
    l2, v2 = np.linalg.eigh(P.T @ facts.cov @ P)
    ratio = float(l2[1] / max(l2[0], 1e-300))
    method = "principal-axis"
    x = P @ v2[:, 1]
    # a single left-right mirror plane that contains up holds forward (Suzanne is wider
    # than deep: her major horizontal axis runs ear to ear, across her mirror)
    side_mirrors = [m for m in mirrors if abs(m @ up) < np.sin(np.radians(MIRROR_PLANE_DEG))]
    if len(side_mirrors) == 1 and len(mirrors) == 1:
        x = np.cross(up, side_mirrors[0])
        method = "mirror-plane"
    elif ratio < MOMENT_TIE_RATIO:
        q = facts.hull_pts @ P
        T2, ext = trimesh.bounds.oriented_bounds_2D(q)
        axes2 = T2[:2, :2]  # rows: rectangle axes in (b1, b2) coordinates
        cand = [P @ axes2[0], P @ axes2[1]]
        if max(ext) / max(min(ext), 1e-300) >= 1.02:
            x = cand[int(np.argmax(ext))]
            method = "bounding-rectangle"
        else:
            skews = np.abs(surface_skewness(mesh, facts.com, np.array(cand)))
            x = cand[int(np.argmax(skews))] if abs(skews[0] - skews[1]) > MIN_SKEW else cand[0]
            method = "bounding-rectangle-skew"
    x = x - (x @ up) * up
    return x / np.linalg.norm(x), method, ratio


def _choose_forward(mesh: trimesh.Trimesh, facts: _SurfaceFacts, up: np.ndarray, mirrors: list[np.ndarray],
                    declared_forward: np.ndarray | None) -> _ForwardChoice:
    """Forward axis (:func:`_forward_axis`) and its sign: the declared front where it lies
    along the axis, else the long tail (skewness) along forward, else along the side;
    then the frame ``R``, ``T`` (origin: bounding-box centre in canonical axes)."""
    com = facts.com
    x, method, ratio = _forward_axis(mesh, facts, up, mirrors)
    z = np.cross(x, up)
    skew_x, skew_z = np.asarray(surface_skewness(mesh, com, np.array([x, z])))
    sign_method = "skew-forward"
    d_fw = None
    if declared_forward is not None:
        d_fw = np.asarray(declared_forward, dtype=np.float64).reshape(3)
        d_fw = d_fw - (d_fw @ up) * up
        d_fw = d_fw / np.linalg.norm(d_fw) if np.linalg.norm(d_fw) > 1e-9 else None
    if d_fw is not None and abs(d_fw @ x) >= np.cos(np.radians(DECLARED_FORWARD_DEG)):
        x = x * np.sign(d_fw @ x)
        sign_method = "declared"
    elif abs(skew_x) >= MIN_SKEW:
        x = x * np.sign(skew_x)
    elif abs(skew_z) >= MIN_SKEW:
        z = z * np.sign(skew_z)
        x = np.cross(up, z)
        sign_method = "skew-side"
    else:
        sign_method = "balanced"
    z = np.cross(x, up)
    if sign_method != "balanced":
        skew_x, skew_z = np.asarray(surface_skewness(mesh, com, np.array([x, z])))
    R = np.vstack([x, up, z])
    rotated = facts.verts @ R.T
    centre = 0.5 * (rotated.min(axis=0) + rotated.max(axis=0))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -centre
    return _ForwardChoice(x, z, R, T, ratio, method, sign_method, float(skew_x), float(skew_z))


def _upright_confidence(up: _UpChoice, R: np.ndarray, sym: Symmetry, warnings: list[str]) -> float:
    """0-1: how much more stable the chosen resting face is than the best one that is a
    different pose (not the same side, not a symmetry of it); near-ties get a warning."""
    for c in ([] if up.method == "category-prior" else up.pool[1:]):
        u2 = R @ (-c.normal)
        if u2[1] > np.cos(np.radians(10.0)) or _up_explained_by_symmetry(u2, sym):
            continue
        confidence = float(np.clip(1.0 - c.score / max(up.best.score, 1e-300), 0.0, 1.0))
        if confidence < 0.05:
            warnings.append(f"upright is a near-tie: another resting face is almost as stable "
                            f"({c.tipping_deg:.1f} vs {up.best.tipping_deg:.1f} deg tipping angle)")
        return confidence
    return 1.0


def _capped_up_confidence(up: _UpChoice, upright_confidence: float, facts: _SurfaceFacts,
                          up_prior: VerticalPrior | None, warnings: list[str]) -> float:
    """:func:`_up_confidence`, at most :data:`LOW_UP_CONFIDENCE` where the up overruled a
    declared one or contradicts the category's vertical prior (with a warning)."""
    confidence = _up_confidence(up.origin, up.method, upright_confidence, up.declared)
    if up.declared is not None and up.origin != "declared":
        confidence = min(confidence, LOW_UP_CONFIDENCE)
    if up_prior is not None and not facts.flat \
            and vertical_ratio(facts.hull_pts, up.up, up_prior.role) < VERTICAL_CONTRADICT_RATIO:
        height, short, long = vertical_extents(facts.hull_pts, up.up)
        lying = "lies down" if up_prior.role == "tall" else "stands on edge"
        warnings.append(f"usually {up_prior.role} ({up_prior.by}) but {lying} in this frame "
                        f"(height {height:.3g}, horizontal {short:.3g} x {long:.3g} source units): check its up")
        confidence = min(confidence, LOW_UP_CONFIDENCE)
    return confidence


def propose_canonical(mesh: trimesh.Trimesh, colors: ColorsLike = None, tol: float = 0.01,
                      declared_up: np.ndarray | None = None, declared_forward: np.ndarray | None = None,
                      declared_by: str = "the file", up_prior: VerticalPrior | None = None) -> CanonicalProposal:
    """Canonical frame and symmetry proposal for ``mesh`` (any units, any pose).

    mesh: the joined source scene (vertices ``(n, 3)``, any unit). colors: see
    :data:`ColorsLike` (used for the symmetry label only). tol: symmetry tolerance,
    mean surface distance relative to the diameter. declared_up: ``(3,)`` the up axis the
    file declares, in source coordinates (glTF: ``+y``), or ``None`` (nothing trustworthy:
    stability decides); it wins when the model can stand on it (see
    :func:`declared_stance`). declared_forward: ``(3,)`` the front the file declares
    (glTF: ``+z``), used only for the sign of the geometric forward axis when it lies
    along it. declared_by: where the declaration comes from (for the reason text).
    up_prior: which extent the category usually has vertical
    (:func:`pipeline.assets.scale.vertical_prior`); without a declared up, a resting face
    that fits it wins over a more stable one that does not (up origin ``category-prior``).
    Any up that contradicts it, or overrules a declared up, gets a warning and at most
    :data:`LOW_UP_CONFIDENCE`. Deterministic; large meshes use a bounded number of surface samples (moments and the
    hull use every vertex). Raises :class:`pipeline.core.errors.InputError` for meshes without
    finite, non-degenerate faces.

    Stages: surface facts, up (:func:`_choose_up`), forward (:func:`_choose_forward`),
    symmetry in the canonical frame, then confidences and the review warnings.
    """
    from .symmetry_detect import detect_symmetry, transformed_samples

    t0 = time.perf_counter()
    timings: dict = {}
    warnings: list = []
    facts = _surface_facts(mesh, colors)
    t1 = time.perf_counter()
    timings["sample"] = t1 - t0
    mirrors, mirror_scores = _principal_mirrors(facts, tol)
    up = _choose_up(mesh, facts, mirrors, declared_up, declared_by, up_prior, warnings)
    t2 = time.perf_counter()
    timings["upright"] = t2 - t1
    fw = _choose_forward(mesh, facts, up.up, mirrors, declared_forward)
    t3 = time.perf_counter()
    timings["forward"] = t3 - t2
    canon_samples = transformed_samples(facts.samples, fw.R, fw.R @ facts.com + fw.T[:3, 3])
    sym, sym_scores = detect_symmetry(None, tol=tol, samples=canon_samples)
    t4 = time.perf_counter()
    timings["symmetry"] = t4 - t3
    timings["total"] = t4 - t0

    upright_confidence = _upright_confidence(up, fw.R, sym, warnings)
    up_confidence = _capped_up_confidence(up, upright_confidence, facts, up_prior, warnings)
    sign_moot = sym.order_about["y"] >= 2  # a turn about up maps forward onto backward
    forward_confidence = _forward_confidence(fw.method, fw.ratio, fw.sign_method, fw.skew_x, fw.skew_z, sym, sign_moot)
    if fw.ratio < MOMENT_TIE_RATIO and not sym.continuous_axes and sym.y not in ("quarter",):
        warnings.append(f"horizontal principal moments nearly tie (ratio {fw.ratio:.3f}): forward from the {fw.method}")
    if fw.sign_method == "balanced" and sym.y == "none":
        warnings.append("forward sign is undecided (no skewness along forward or side, no 180 deg symmetry about up)")

    best, pool = up.best, up.pool
    scores = {
        "up_method": up.method,
        "tipping_deg": best.tipping_deg,
        "contact": best.contact,
        "rest_score": best.score,
        "upright_confidence": upright_confidence,
        "second_tipping_deg": pool[1].tipping_deg if len(pool) > 1 else None,
        "mirror_distance": mirror_scores,
        "n_mirrors": len(mirrors),
        "horizontal_moment_ratio": fw.ratio,
        "up_origin": up.origin,
        "up_prior": None if up_prior is None else up_prior.to_dict(),
        "forward_origin": "geometry",
        "up_confidence": up_confidence,
        "up_reason": up.reason,
        "declared_up_tipping_deg": None if up.declared is None else up.declared.tipping_deg,
        "legs": None if up.legs is None else up.legs.to_dict(),
        "forward_confidence": forward_confidence,
        "forward_sign_guess": fw.sign_method != "declared" and not sign_moot,
        "forward_method": fw.method,
        "sign_method": fw.sign_method,
        "skew_forward": fw.skew_x,  # along the final axes
        "skew_side": fw.skew_z,
        "diameter": facts.scale,
        "symmetry": sym_scores,
    }
    return CanonicalProposal(T=fw.T, symmetry=sym, up_source=up.up, forward_source=fw.x, scores=scores,
                             warnings=warnings, timings=timings)


def reframe(mesh: trimesh.Trimesh, prop: CanonicalProposal, up: np.ndarray, forward: np.ndarray,
            colors: ColorsLike = None, tol: float = 0.01, origin: str = "orient-cmd",
            confidence: float | None = None, reason: str = "") -> CanonicalProposal:
    """``prop`` with its axes replaced: ``up (3,)`` and ``forward (3,)`` in source
    coordinates (forward is made perpendicular to up). The origin is re-centred on the
    bounding box and the symmetry re-detected in the new axes; ``scores`` keep the
    geometric figures and gain ``up_origin`` / ``forward_origin`` = ``origin``, the
    ``confidence`` (0-1, for both) and the ``reason``. Raises :class:`ValueError` for
    zero or parallel vectors."""
    from .symmetry_detect import SurfaceSamples, detect_symmetry, transformed_samples

    up = np.asarray(up, dtype=np.float64).reshape(3)
    forward = np.asarray(forward, dtype=np.float64).reshape(3)
    if not (np.isfinite(up).all() and np.isfinite(forward).all()) or np.linalg.norm(up) < 1e-9:
        raise ValueError("up must be a finite, non-zero vector")
    up = up / np.linalg.norm(up)
    x = forward - (forward @ up) * up
    if np.linalg.norm(x) < 1e-6 * max(float(np.linalg.norm(forward)), 1e-300):
        raise ValueError("forward is parallel to up")
    x /= np.linalg.norm(x)
    R = np.vstack([x, up, np.cross(x, up)])
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    rotated = verts @ R.T
    centre = 0.5 * (rotated.min(axis=0) + rotated.max(axis=0))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -centre
    samples = SurfaceSamples(mesh, colors=colors, diameter=prop.scores.get("diameter"))
    sym, sym_scores = detect_symmetry(None, tol=tol, samples=transformed_samples(samples, R, -centre))
    scores = dict(prop.scores)
    conf = float(np.clip(confidence if confidence is not None else 0.5, 0.0, 1.0))
    scores.update({"up_origin": origin, "forward_origin": origin, "up_confidence": conf, "forward_confidence": conf,
                   "forward_sign_guess": False, "up_reason": reason or f"proposed by {origin}", "symmetry": sym_scores,
                   "geometric_up_source": np.asarray(prop.up_source).tolist(),
                   "geometric_forward_source": np.asarray(prop.forward_source).tolist()})
    return CanonicalProposal(T=T, symmetry=sym, up_source=up, forward_source=x, scores=scores,
                             warnings=list(prop.warnings), timings=dict(prop.timings))
