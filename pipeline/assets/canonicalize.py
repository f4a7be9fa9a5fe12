"""Automatic canonical-frame proposals: upright, forward and origin of a mesh.

The canonical frame (``pipeline/frames.py``): forward = +x, up = +y, origin at the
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

import numpy as np
import trimesh

from ..errors import InputError
from ..symmetry import Symmetry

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
    ``symmetry``: the proposed :class:`~pipeline.symmetry.Symmetry` (in canonical axes).
    ``up_source``, ``forward_source``: ``(3,)`` unit vectors in source coordinates.
    ``scores``: figures behind each decision: ``up_method``, ``tipping_deg``, ``contact``,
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


def surface_skewness(mesh: trimesh.Trimesh, centroid: np.ndarray, directions: np.ndarray) -> np.ndarray:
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


def _rest_candidates(hull_pts: np.ndarray, com: np.ndarray, scale: float, mesh: trimesh.Trimesh) -> list[dict]:
    """Resting poses on the convex hull: for each hull plane (largest first) the contact
    polygon (hull vertices within ``CONTACT_TOL`` of the plane), the height of the
    centre of mass above it, the stability margin of its projection inside the polygon
    and the contact fraction (area of mesh faces lying flat in the plane / polygon area:
    1 for a flat bottom, ~0 for a rim, an edge or a slanted hull plane).

    Returns dicts ``{"normal" (3,) outward, "tipping_deg", "margin", "height", "area",
    "contact", "score"}``; ``score = tipping_deg * (0.5 + 0.5 * contact)`` in degrees.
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
    group_normal, group_area = [], []
    for i in order:
        if not unassigned[i]:
            continue
        members = unassigned & (normals @ normals[i] > CLUSTER_COS)
        unassigned &= ~members
        n = (normals[members] * areas[members, None]).sum(axis=0)
        group_normal.append(n / np.linalg.norm(n))
        group_area.append(float(areas[members].sum()))
        if len(group_area) >= 4 * MAX_REST_CANDIDATES:
            break
    group_normal, group_area = np.asarray(group_normal), np.asarray(group_area)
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
        contact = float(min(1.0, flat_area(n, top) / poly_area)) if poly_area > 0 else 0.0
        tipping = float(np.degrees(np.arctan2(margin, max(height, 1e-300))))
        out.append({"normal": n, "tipping_deg": tipping, "margin": margin, "height": height,
                    "area": float(group_area[g]), "contact": contact, "score": tipping * (0.5 + 0.5 * contact)})
    return out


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


def propose_canonical(mesh: trimesh.Trimesh, colors: ColorsLike = None, tol: float = 0.01) -> CanonicalProposal:
    """Canonical frame and symmetry proposal for ``mesh`` (any units, any pose).

    mesh: the joined source scene (vertices ``(n, 3)``, any unit). colors: see
    :data:`ColorsLike` (used for the symmetry label only). tol: symmetry tolerance,
    mean surface distance relative to the diameter. Deterministic; large meshes use a
    bounded number of surface samples (moments and the hull use every vertex). Raises
    :class:`pipeline.errors.InputError` for meshes without finite, non-degenerate faces.
    """
    from .symmetry_detect import (
        SurfaceSamples,
        detect_symmetry,
        points_diameter,
        transformed_samples,
    )

    t0 = time.perf_counter()
    timings: dict = {}
    warnings: list = []
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    if len(mesh.faces) == 0 or len(verts) < 4:
        raise InputError("mesh has no triangles")
    if not np.isfinite(verts).all():
        raise InputError("mesh has non-finite (NaN/inf) vertices")
    if mesh.area <= 0:
        raise InputError("mesh has no surface area (all faces degenerate)")
    com, cov, _area = surface_moments(mesh)
    evals, evecs = np.linalg.eigh(cov)
    from scipy.spatial import ConvexHull

    flat = False
    try:
        hull_pts = verts[ConvexHull(verts).vertices]
    except Exception:  # all vertices in one plane (a decal, a sheet): it lies on that plane
        flat = True
        plane = np.unique(np.round(verts, 12), axis=0)
        hull_pts = plane[np.linspace(0, len(plane) - 1, min(len(plane), 20000)).astype(int)]
    scale = points_diameter(hull_pts)
    # samples about the surface centroid, so mirror tests reflect through it
    samples = transformed_samples(SurfaceSamples(mesh, colors=colors, diameter=scale), np.eye(3), -com)
    t1 = time.perf_counter()
    timings["sample"] = t1 - t0

    # --- upright --------------------------------------------------------------------
    mirrors = []
    mirror_scores = []
    for i in range(3):
        e = evecs[:, i]
        H = np.eye(3) - 2.0 * np.outer(e, e)
        sc = samples.rotation_score(H)
        mirror_scores.append(sc["distance"])
        if sc["distance"] < tol and sc["outliers"] < 0.01:
            mirrors.append(e)
    if flat:
        # normal of the plane, pointing where the faces (area-weighted) face: the visible side up
        n = evecs[:, 0]
        facing = float(np.asarray(mesh.area_faces) @ (np.asarray(mesh.face_normals) @ n))
        n = n if facing >= 0 else -n
        candidates = [{"normal": -n, "tipping_deg": 90.0, "margin": 0.0, "height": 0.0, "area": float(mesh.area),
                       "contact": 1.0, "score": 90.0}]
        warnings.append("flat mesh (all vertices in one plane): up is the plane normal on the side the faces face")
    else:
        candidates = _rest_candidates(hull_pts, com, scale, mesh)
    in_mirror = [c for c in candidates
                 if any(abs(c["normal"] @ m) < np.sin(np.radians(MIRROR_PLANE_DEG)) for m in mirrors)]
    # the mirror rule only where it leaves a real stand (a flat wrench's mirror plane is
    # its mid-plane: it lies flat, across its mirror)
    pool = in_mirror if in_mirror and max(c["tipping_deg"] for c in in_mirror) >= MIN_MIRROR_STAND_DEG else candidates
    pool = sorted(pool, key=lambda c: (-round(c["score"], 6), -c["area"]))
    best = pool[0]
    up = -best["normal"]
    up_method = "resting-face"
    if best["tipping_deg"] < MIN_TIPPING_DEG:
        k = int(np.argmax(np.abs(evecs.T @ up)))
        up = evecs[:, k] * np.sign(evecs[:, k] @ up)
        up_method = "principal-axis"
        warnings.append(f"no flat resting face (best tipping angle {best['tipping_deg']:.1f} deg): up from the principal axis nearest it")
    t2 = time.perf_counter()
    timings["upright"] = t2 - t1

    # --- forward --------------------------------------------------------------------
    b1, b2 = _plane_basis(up)
    P = np.column_stack([b1, b2])
    l2, v2 = np.linalg.eigh(P.T @ cov @ P)
    ratio = float(l2[1] / max(l2[0], 1e-300))
    forward_method = "principal-axis"
    x = P @ v2[:, 1]
    if ratio < MOMENT_TIE_RATIO:
        q = hull_pts @ P
        T2, ext = trimesh.bounds.oriented_bounds_2D(q)
        axes2 = T2[:2, :2]  # rows: rectangle axes in (b1, b2) coordinates
        cand = [P @ axes2[0], P @ axes2[1]]
        if max(ext) / max(min(ext), 1e-300) >= 1.02:
            x = cand[int(np.argmax(ext))]
            forward_method = "bounding-rectangle"
        else:
            skews = np.abs(surface_skewness(mesh, com, np.array(cand)))
            x = cand[int(np.argmax(skews))] if abs(skews[0] - skews[1]) > MIN_SKEW else cand[0]
            forward_method = "bounding-rectangle-skew"
    x = x - (x @ up) * up
    x /= np.linalg.norm(x)
    z = np.cross(x, up)
    skew_x, skew_z = surface_skewness(mesh, com, np.array([x, z]))
    sign_method = "skew-forward"
    if abs(skew_x) >= MIN_SKEW:
        x = x * np.sign(skew_x)
    elif abs(skew_z) >= MIN_SKEW:
        z = z * np.sign(skew_z)
        x = np.cross(up, z)
        sign_method = "skew-side"
    else:
        sign_method = "balanced"
    z = np.cross(x, up)
    if sign_method != "balanced":
        skew_x, skew_z = surface_skewness(mesh, com, np.array([x, z]))
    R = np.vstack([x, up, z])
    rotated = verts @ R.T
    centre = 0.5 * (rotated.min(axis=0) + rotated.max(axis=0))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -centre
    t3 = time.perf_counter()
    timings["forward"] = t3 - t2

    # --- symmetry -------------------------------------------------------------------
    canon_samples = transformed_samples(samples, R, R @ com - centre)
    sym, sym_scores = detect_symmetry(None, tol=tol, samples=canon_samples)
    t4 = time.perf_counter()
    timings["symmetry"] = t4 - t3
    timings["total"] = t4 - t0

    # the best resting face that is a different pose (not the same side, not a symmetry
    # of it): its score sets the upright confidence; near-ties are flagged for review
    upright_confidence = 1.0
    for c in pool[1:]:
        u2 = R @ (-c["normal"])
        if u2[1] > np.cos(np.radians(10.0)) or _up_explained_by_symmetry(u2, sym):
            continue
        upright_confidence = float(np.clip(1.0 - c["score"] / max(best["score"], 1e-300), 0.0, 1.0))
        if upright_confidence < 0.05:
            warnings.append(f"upright is a near-tie: another resting face is almost as stable "
                            f"({c['tipping_deg']:.1f} vs {best['tipping_deg']:.1f} deg tipping angle)")
        break
    if ratio < MOMENT_TIE_RATIO and not sym.continuous_axes and sym.y not in ("quarter",):
        warnings.append(f"horizontal principal moments nearly tie (ratio {ratio:.3f}): forward from the {forward_method}")
    if sign_method == "balanced" and sym.y == "none":
        warnings.append("forward sign is undecided (no skewness along forward or side, no 180 deg symmetry about up)")

    scores = {
        "up_method": up_method,
        "tipping_deg": best["tipping_deg"],
        "contact": best["contact"],
        "rest_score": best["score"],
        "upright_confidence": upright_confidence,
        "second_tipping_deg": pool[1]["tipping_deg"] if len(pool) > 1 else None,
        "mirror_distance": mirror_scores,
        "n_mirrors": len(mirrors),
        "horizontal_moment_ratio": ratio,
        "forward_method": forward_method,
        "sign_method": sign_method,
        "skew_forward": float(skew_x),  # along the final axes
        "skew_side": float(skew_z),
        "diameter": scale,
        "symmetry": sym_scores,
    }
    return CanonicalProposal(T=T, symmetry=sym, up_source=up, forward_source=x, scores=scores,
                             warnings=warnings, timings=timings)
