"""Symmetry proposals: which rotations about the canonical axes map the object onto itself.

For each canonical axis (x, y, z) the surface is rotated by 180°, 90° and a few
angles that no finite tessellation is symmetric under (the continuous test) and
compared with itself by a symmetric surface distance: surface samples, a KD-tree,
point-to-plane distance plus the tangential offset beyond the sampling spacing,
relative to the diameter. With colours a rotation must also map colours onto colours
(the 180°-printed box is ``y-half`` although its shape is ``box``). The label is the
normalized group of the rotations that pass, and every element of that group is
verified again, so the label never claims more than was measured.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..core.errors import InputError
from ..core.symmetry import AXES, Symmetry, SymmetryError, axis_rotation

#: Surface samples used for symmetry tests (bounded, so 200k-face meshes stay fast): the
#: reference set, and the subset that is rotated and looked up in it.
N_SYMMETRY_POINTS = 6000
N_QUERY_POINTS = 2000
#: Angles (degrees) of the continuous test: no n-fold symmetry with n <= 12 contains
#: all of them, while a 32-gon tessellation of a circle deviates by < 0.5 % of its radius.
CONTINUOUS_TEST_DEG = (23.0, 51.0, 137.0)
#: A sample point is an outlier when farther than this (relative to the diameter).
OUTLIER_DISTANCE = 0.04
#: Largest fraction of outliers (or colour mismatches) a symmetry may have.
MAX_OUTLIER_FRACTION = 0.01
MAX_COLOR_MISMATCH = 0.03
#: Mean absolute RGB difference (0-1) above which two surface points differ in colour.
COLOR_THRESHOLD = 0.15


# --- surface sampling -------------------------------------------------------------
def sample_surface(mesh: trimesh.Trimesh, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-weighted random surface samples, deterministic for a given ``seed``.

    Returns ``points (n, 3)`` (mesh units), ``face_index (n,)`` and ``barycentric (n, 3)``.
    """
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    total = area.sum()
    if not np.isfinite(total) or total <= 0:
        raise InputError("mesh has no surface area (all faces degenerate)")
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(area) / total
    face = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), len(area) - 1)
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    bary = np.column_stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2])
    points = np.einsum("ni,nij->nj", bary, tri[face])
    return points, face, bary


def surface_color_sampler(mesh: trimesh.Trimesh) -> Callable | None:
    """A colour sampler for the mesh's own visuals, or ``None`` if it has none.

    Returns ``f(face_index (n,), barycentric (n, 3)) -> (n, 3)`` float RGB in 0-1:
    UV-interpolated texture lookup (nearest texel, wrapping) for ``TextureVisuals``
    with an image; interpolated vertex colours or face colours for ``ColorVisuals``.
    """
    visual = getattr(mesh, "visual", None)
    if visual is None:
        return None
    if getattr(visual, "kind", None) == "texture":
        uv = getattr(visual, "uv", None)
        material = getattr(visual, "material", None)
        image = None
        if material is not None:
            image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
        if uv is None or image is None or len(uv) != len(mesh.vertices):
            return None
        img = np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0
        h, w = img.shape[:2]
        uv = np.asarray(uv, dtype=np.float64)
        faces = np.asarray(mesh.faces)

        def sample_texture(face_index, bary):
            fuv = np.einsum("ni,nij->nj", bary, uv[faces[face_index]])
            # trimesh keeps UVs with v up (OpenGL); image rows go down.
            col = np.floor(np.mod(fuv[:, 0], 1.0) * w).astype(int).clip(0, w - 1)
            row = np.floor((1.0 - np.mod(fuv[:, 1], 1.0)) * h).astype(int).clip(0, h - 1)
            return img[row, col]

        return sample_texture
    if getattr(visual, "kind", None) == "vertex":
        return _array_sampler(mesh, np.asarray(visual.vertex_colors))
    if getattr(visual, "kind", None) == "face":
        return _array_sampler(mesh, np.asarray(visual.face_colors))
    return None


def _array_sampler(mesh: trimesh.Trimesh, colors: np.ndarray) -> Callable:
    """Sampler for per-vertex ``(n_vertices, 3|4)`` or per-face ``(n_faces, 3|4)`` colours."""
    c = np.asarray(colors)
    c = c[:, :3].astype(np.float64) / (255.0 if c.dtype.kind in "ui" or c.max() > 1.0 else 1.0)
    faces = np.asarray(mesh.faces)
    if len(c) == len(mesh.vertices) and len(c) != len(faces):
        return lambda face_index, bary: np.einsum("ni,nij->nj", bary, c[faces[face_index]])
    if len(c) == len(faces):
        return lambda face_index, bary: c[face_index]
    raise InputError(f"colors have {len(c)} rows; expected one per vertex ({len(mesh.vertices)}) or face ({len(faces)})")


def resolve_colors(mesh: trimesh.Trimesh, colors) -> Callable | None:
    """Normalize the ``colors`` argument (see :data:`pipeline.assets.canonicalize.ColorsLike`)
    to a sampler ``f(face_index, barycentric) -> (n, 3)`` or ``None``."""
    if colors is None:
        return None
    if isinstance(colors, str):
        if colors != "auto":
            raise InputError(f"unknown colors option {colors!r} (expected 'auto', an array or a callable)")
        return surface_color_sampler(mesh)
    if callable(colors):
        return colors
    return _array_sampler(mesh, np.asarray(colors))


# --- distances --------------------------------------------------------------------
@dataclass(frozen=True)
class RotationScore:
    """How well one rotation maps a surface onto itself (:meth:`SurfaceSamples.rotation_score`):
    ``distance``: mean surface distance / diameter; ``outliers``: fraction of samples
    farther than :data:`OUTLIER_DISTANCE`; ``color``: fraction of colour mismatches, or
    ``None`` without colours (all unitless)."""

    distance: float
    outliers: float
    color: float | None = None

    @classmethod
    def worst(cls, scores: Sequence[RotationScore]) -> RotationScore:
        """The largest of each figure over ``scores`` (one surface, so all or none have colours)."""
        return cls(distance=max(s.distance for s in scores), outliers=max(s.outliers for s in scores),
                   color=None if scores[0].color is None else max(s.color or 0.0 for s in scores))

    def to_dict(self) -> dict:
        """``{"distance", "outliers", "color"}`` (the symmetry scores of a catalog record)."""
        return {"distance": self.distance, "outliers": self.outliers, "color": self.color}


class SurfaceSamples:
    """Samples of one surface for repeated self-comparisons under rotations.

    points ``(n, 3)``, normals ``(n, 3)``, colors ``(n, 3)`` or ``None``; ``spacing``:
    mean distance between neighbouring samples (mesh units); ``diameter``: mesh units.
    The first ``n_query`` samples (a uniform subset: samples are in random order) are the
    ones rotated; the dense reference keeps colour edges and spacing slack small.
    """

    def __init__(self, mesh: trimesh.Trimesh, n: int = N_SYMMETRY_POINTS, colors=None, seed: int = 0,
                 diameter: float | None = None, n_query: int = N_QUERY_POINTS):
        self.points, face, bary = sample_surface(mesh, n, seed)
        self.n_query = min(int(n_query), n)
        self.normals = np.asarray(mesh.face_normals, dtype=np.float64)[face]
        sampler = resolve_colors(mesh, colors)
        self.colors = None if sampler is None else np.asarray(sampler(face, bary), dtype=np.float64)[:, :3]
        self.tree = cKDTree(self.points)
        self.spacing = float(np.sqrt(mesh.area / n))
        self.diameter = float(diameter) if diameter is not None else mesh_diameter(mesh)

    def directed(self, query: np.ndarray, query_colors: np.ndarray | None, k: int = 6) -> tuple[np.ndarray, np.ndarray | None]:
        """Distance of each query point ``(m, 3)`` to this surface and, with colours, the
        smallest colour difference among its ``k`` nearest samples within the spacing.

        Distance: ``sqrt(d_normal^2 + max(0, d_tangent - spacing)^2)`` to the nearest
        sample, so two independent samplings of one surface give ~0 rather than the
        sampling spacing. Returns ``dist (m,)`` and ``color_diff (m,)`` (0-1) or ``None``.
        """
        d, idx = self.tree.query(query, k=k)
        diff = query[:, None, :] - self.points[idx]
        dn = np.abs(np.einsum("mkj,mkj->mk", diff, self.normals[idx]))
        dt = np.sqrt(np.maximum(d * d - dn * dn, 0.0))
        dist = np.sqrt(dn * dn + np.maximum(dt - self.spacing, 0.0) ** 2).min(axis=1)
        if self.colors is None or query_colors is None:
            return dist, None
        cd = np.abs(self.colors[idx] - query_colors[:, None, :]).mean(axis=2)
        cd = np.where(d <= 2.0 * self.spacing, cd, 1.0)  # only neighbours on the same spot count
        return dist, cd.min(axis=1)

    def rotation_score(self, R: np.ndarray) -> RotationScore:
        """Symmetric self-distance under rotation ``R (3, 3)`` about the origin (worst of
        the two directions ``R`` and ``R^T``)."""
        R = np.asarray(R, dtype=np.float64)
        key = np.round(R, 9).tobytes()
        cache = self.__dict__.setdefault("_scores", {})
        if key in cache:
            return cache[key]
        distance, outliers, color = 0.0, 0.0, None
        # R^T gives the reverse direction; for involutions (180° turns, mirrors) it is R
        for M in ((R,) if np.allclose(R, R.T, atol=1e-12) else (R, R.T)):
            q = slice(0, self.n_query)
            dist, cd = self.directed(self.points[q] @ M.T, None if self.colors is None else self.colors[q])
            rel = dist / self.diameter
            distance = max(distance, float(rel.mean()))
            outliers = max(outliers, float((rel > OUTLIER_DISTANCE).mean()))
            if cd is not None:
                color = max(color or 0.0, float((cd > COLOR_THRESHOLD).mean()))
        out = RotationScore(distance=distance, outliers=outliers, color=color)
        cache[key] = out
        return out


def mesh_diameter(mesh: trimesh.Trimesh) -> float:
    """Largest distance between two vertices of ``mesh`` (see :func:`points_diameter`)."""
    from scipy.spatial import ConvexHull

    v = np.asarray(mesh.vertices, dtype=np.float64)
    try:
        v = v[ConvexHull(v).vertices]
    except Exception:  # flat or degenerate: all vertices
        pass
    return points_diameter(v)


def points_diameter(pts: np.ndarray, max_points: int = 3000) -> float:
    """Largest distance between two of ``pts (n, 3)`` (pass convex-hull vertices): exact up
    to ``max_points`` points, else over a deterministic, evenly strided subset."""
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) > max_points:
        pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(int)]
    best = 0.0
    for start in range(0, len(pts), 512):
        block = pts[start:start + 512]
        best = max(best, float(np.sqrt(((block[:, None, :] - pts[None, :, :]) ** 2).sum(-1)).max()))
    return best


# --- detection --------------------------------------------------------------------
def _passes(score: RotationScore, tol: float) -> bool:
    ok = score.distance < tol and score.outliers < MAX_OUTLIER_FRACTION
    if score.color is not None:
        ok = ok and score.color < MAX_COLOR_MISMATCH
    return ok


def detect_symmetry(mesh_canonical: trimesh.Trimesh | None, colors=None, tol: float = 0.01,
                    samples: SurfaceSamples | None = None) -> tuple[Symmetry, dict]:
    """Symmetry label of a mesh already in its canonical frame (axes and origin).

    colors: as :data:`pipeline.assets.canonicalize.ColorsLike`. tol: largest mean
    surface distance relative to the diameter for a rotation to count as a symmetry
    (also: < 1 % of points off by more than 4 % of the diameter, and with colours < 3 %
    of points changing colour). samples: precomputed :class:`SurfaceSamples` of
    ``mesh_canonical`` (then ``colors`` is ignored and the mesh may be ``None``).
    Returns the normalized :class:`Symmetry` (every element of its group verified) and
    scores ``{"x": {"half": {"distance", "outliers", "color", "ok"}, "quarter": ...,
    "any": ...}, "y": ..., "z": ..., "verified": group order checked, "diameter": D,
    "n_points": rotated samples, "n_reference": n, "colors": bool}`` ("quarter" and "any" only where "half" passed).
    """
    if samples is None:
        if mesh_canonical is None:
            raise ValueError("detect_symmetry needs the mesh or its samples")
        samples = SurfaceSamples(mesh_canonical, colors=colors)
    s = samples
    scores: dict = {"diameter": s.diameter, "n_points": int(s.n_query), "n_reference": int(len(s.points)),
                    "colors": s.colors is not None}
    found: dict = {}
    for axis in AXES:
        per: dict = {}
        half = s.rotation_score(axis_rotation(axis, np.pi))
        half_ok = _passes(half, tol)
        per["half"] = {**half.to_dict(), "ok": half_ok}
        order = "none"
        if half_ok:
            order = "half"
            quarter = s.rotation_score(axis_rotation(axis, np.pi / 2))
            quarter_ok = _passes(quarter, tol)
            per["quarter"] = {**quarter.to_dict(), "ok": quarter_ok}
            if quarter_ok:
                order = "quarter"
        # continuous: only where the 180° turn holds (a surface of revolution has it);
        # stops at the first angle that fails
        if half_ok:
            cont = []
            for a in CONTINUOUS_TEST_DEG:
                cont.append(s.rotation_score(axis_rotation(axis, np.radians(a))))
                if not _passes(cont[-1], tol):
                    break
            any_ok = len(cont) == len(CONTINUOUS_TEST_DEG) and all(_passes(c, tol) for c in cont)
            per["any"] = {**RotationScore.worst(cont).to_dict(), "ok": any_ok}
            if any_ok:
                order = "any"
        scores[axis] = per
        found[axis] = order
    sym = _verified_symmetry(found, s, tol, scores)
    return sym, scores


def _verified_symmetry(found: dict, s: SurfaceSamples, tol: float, scores: dict) -> Symmetry:
    """Normalize the per-axis findings and check every rotation of the resulting group;
    when the closure claims an unmeasured rotation that fails, drop the weakest axis."""
    rank = {"none": 0, "half": 1, "quarter": 2, "any": 3}
    axes = dict(found)
    while True:
        try:
            sym = Symmetry.from_axes(axes)
        except SymmetryError:
            sym = None
        if sym is not None:
            group = sym.discrete_group() if sym.continuous_axes else sym.group()
            bad = [G for G in group[1:] if not _passes(s.rotation_score(G), tol)]
            if not bad:
                scores["verified"] = int(len(group))
                return sym
        active = [a for a in AXES if axes[a] != "none"]
        if not active:
            return Symmetry()
        # the axis with the weakest evidence goes down one order
        weakest = max(active, key=lambda a: (-rank[axes[a]], scores[a]["half"]["distance"]))
        axes[weakest] = {"any": "half", "quarter": "half", "half": "none"}[axes[weakest]]


def transformed_samples(s: SurfaceSamples, R: np.ndarray, t: np.ndarray) -> SurfaceSamples:
    """The same samples moved by the rigid motion ``x -> R x + t`` (``R (3, 3)``, ``t (3,)``);
    spacing and diameter are unchanged, the KD-tree is rebuilt."""
    out = SurfaceSamples.__new__(SurfaceSamples)
    out.points = s.points @ np.asarray(R).T + np.asarray(t).reshape(1, 3)
    out.normals = s.normals @ np.asarray(R).T
    out.colors = s.colors
    out.tree = cKDTree(out.points)
    out.spacing, out.diameter, out.n_query = s.spacing, s.diameter, s.n_query
    return out


def joined_color_sampler(parts: list) -> Callable | None:
    """Colour sampler ``f(face_index (n,), barycentric (n, 3)) -> (n, 3)`` RGB 0-1 over
    the faces of ``join_parts(parts)``: each part's own texture / colours
    (:func:`pipeline.assets.symmetry_detect.surface_color_sampler`), else its material's
    base colour. ``None`` when no part has any colour information."""
    from .loading import material_base_color

    samplers = [surface_color_sampler(p) for p in parts]
    if all(s is None for s in samplers):
        return None
    offsets = np.cumsum([0] + [len(p.faces) for p in parts])
    base = np.array([material_base_color(p)[:3] / 255.0 for p in parts])

    def sample(face_index: np.ndarray, barycentric: np.ndarray) -> np.ndarray:
        face_index = np.asarray(face_index)
        out = np.empty((len(face_index), 3))
        part_of = np.searchsorted(offsets, face_index, side="right") - 1
        for k in np.unique(part_of):
            m = part_of == k
            if samplers[k] is None:
                out[m] = base[k]
            else:
                out[m] = samplers[k](face_index[m] - offsets[k], np.asarray(barycentric)[m])
        return out

    return sample
