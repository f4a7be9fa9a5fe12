"""External texture variants: textured meshes an outside tool (a texturing or
text-to-3D model such as Trellis) made from a catalog model's geometry, aligned to the
model and checked to be the same shape.

Layout read by :func:`find_external_variants` (``--variants-from DIR``)::

    DIR/<catalog_id>/<name>.glb | <name>.gltf | <name>.obj   # any number, any frame/scale

Each file is aligned to the catalog model's canonical mesh by a similarity transform
(:func:`align_similarity`: principal axes under the 24 axis permutations/flips, then
ICP with scale on surface samples, scipy ``cKDTree``), and accepted when the symmetric
surface distance after alignment — the larger of the two directed 95th-percentile
point-to-surface distances — is at most ``tolerance`` x the model's diameter. A file
that cannot be loaded or is not the same shape is *rejected* with its reason (the
dataset report lists it) and never used.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..core.errors import InputError
from .loading import concatenate_meshes

EXTERNAL_SUFFIXES = (".glb", ".gltf", ".obj")
#: Accepted shape error: symmetric p95 surface distance / model diameter.
DEFAULT_TOLERANCE = 0.02


def find_external_variants(root: str | Path, catalog_id: str) -> list:
    """Sorted variant files of one object under ``root/<catalog_id>/`` (none: ``[]``)."""
    folder = Path(root) / str(catalog_id)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in EXTERNAL_SUFFIXES)


def load_variant_scene(path: str | Path) -> tuple:
    """``(parts, mesh)``: the file's textured parts in its own frame (scene graph
    applied) and their geometry joined. Raises :class:`InputError` naming the file."""
    try:
        scene = trimesh.load_scene(str(path), process=False)
        parts = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    except Exception as e:
        raise InputError(f"cannot load variant mesh: {e}", path) from None
    if not parts:
        raise InputError("variant mesh has no triangles", path)
    mesh = concatenate_meshes([trimesh.Trimesh(p.vertices, p.faces, process=False) for p in parts])
    return parts, mesh


def _samples(mesh: trimesh.Trimesh, n: int, seed: int) -> np.ndarray:
    pts, _ = trimesh.sample.sample_surface(mesh, int(n), seed=int(seed))
    return np.asarray(pts, dtype=np.float64)


def _umeyama(src: np.ndarray, dst: np.ndarray) -> tuple:
    """Least-squares similarity ``dst ≈ s R src + t``: ``(s, R (3, 3), t (3,))``."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / max((a ** 2).sum() / len(src), 1e-18))
    return s, R, mu_d - s * R @ mu_s


def _icp(src: np.ndarray, tree: cKDTree, dst_pts: np.ndarray, T: np.ndarray, iterations: int) -> tuple:
    """Similarity ICP from ``T (4, 4)``; returns ``(T, rms)``."""
    for _ in range(int(iterations)):
        moved = src @ T[:3, :3].T + T[:3, 3]
        _, idx = tree.query(moved)
        s, R, t = _umeyama(src, dst_pts[idx])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = s * R, t
    moved = src @ T[:3, :3].T + T[:3, 3]
    d, _ = tree.query(moved)
    return T, float(np.sqrt(np.mean(d ** 2)))


def _signed_permutations() -> list:
    """The 24 proper rotations mapping coordinate axes to coordinate axes."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            P[np.arange(3), perm] = signs
            if np.linalg.det(P) > 0:
                out.append(P)
    return out


def _proper(E: np.ndarray) -> np.ndarray:
    """Eigenvector matrix ``(3, 3)`` made a rotation (det +1)."""
    E = E.copy()
    if np.linalg.det(E) < 0:
        E[:, 2] *= -1.0
    return E


def align_similarity(moving: trimesh.Trimesh, reference: trimesh.Trimesh, n_coarse: int = 600,
                     n_fine: int = 3000, seed: int = 0) -> tuple:
    """Similarity ``T (4, 4)`` (scale x rotation, translation) mapping ``moving``'s frame
    onto ``reference``'s, and the final RMS sample distance (reference units).

    Both are normalized (sample centroid, RMS radius); principal axes give 24 candidate
    rotations (every axis permutation/flip, so near-equal eigenvalues or symmetric
    shapes are covered); each candidate is refined by a short ICP on ``n_coarse``
    samples, the best by a longer one on ``n_fine``."""
    a_f, b_f = _samples(moving, n_fine, seed), _samples(reference, n_fine, seed + 1)
    ca, cb = a_f.mean(axis=0), b_f.mean(axis=0)
    sa = float(np.sqrt(((a_f - ca) ** 2).sum(axis=1).mean()))
    sb = float(np.sqrt(((b_f - cb) ** 2).sum(axis=1).mean()))
    if sa <= 0 or sb <= 0:
        raise InputError("degenerate mesh (all samples at one point)")
    Ea, Eb = (_proper(np.linalg.eigh(np.cov((x - c).T))[1]) for x, c in ((a_f, ca), (b_f, cb)))
    tree = cKDTree(b_f)
    a_c = a_f[:: max(1, n_fine // n_coarse)]
    best = None
    for P in _signed_permutations():
        R = Eb @ P @ Ea.T
        T = np.eye(4)
        T[:3, :3] = (sb / sa) * R
        T[:3, 3] = cb - T[:3, :3] @ ca
        T, rms = _icp(a_c, tree, b_f, T, 8)
        if best is None or rms < best[1]:
            best = (T, rms)
    assert best is not None  # there are 24 signed permutations
    return _icp(a_f, tree, b_f, best[0], 30)


@dataclass(frozen=True)
class ShapeError:
    """Symmetric surface distance (m) between two meshes in one frame, the larger
    direction's; ``relative``: ``p95_m`` / the model's diameter (unitless), once compared
    with one (:func:`check_external_variant`)."""

    p95_m: float
    mean_m: float
    max_m: float
    relative: float | None = None

    def to_dict(self) -> dict:
        """``{"p95_m", "mean_m", "max_m"[, "relative"]}`` (the variant record's
        ``shape_error``, the rejection's ``error``)."""
        out = {"p95_m": self.p95_m, "mean_m": self.mean_m, "max_m": self.max_m}
        if self.relative is not None:
            out["relative"] = self.relative
        return out


@dataclass(frozen=True)
class VariantCheck:
    """Outcome of :func:`check_external_variant` for the file ``path``: ``accepted``, or a
    ``reason``. ``T_canonical_variant``: ``(4, 4)`` nested list, the similarity taking
    the variant file's coordinates to the catalog model's canonical frame (metres);
    ``scale``: its uniform scale; ``error``: the shape error after it. The last three
    are ``None`` for a file that could not be loaded or aligned."""

    path: str
    accepted: bool
    T_canonical_variant: list | None = None
    scale: float | None = None
    error: ShapeError | None = None
    reason: str | None = None

    def error_dict(self) -> dict | None:
        """:meth:`ShapeError.to_dict` of ``error`` (``None`` when not measured)."""
        return None if self.error is None else self.error.to_dict()

    def to_dict(self) -> dict:
        """``{"path", "accepted", "T_canonical_variant", "scale", "error", "reason"}``."""
        return {"path": self.path, "accepted": self.accepted, "T_canonical_variant": self.T_canonical_variant,
                "scale": self.scale, "error": self.error_dict(), "reason": self.reason}


def shape_error(moving_aligned: trimesh.Trimesh, reference: trimesh.Trimesh, n: int = 3000, seed: int = 0) -> ShapeError:
    """Symmetric surface distance between two meshes in one frame (of the larger
    direction) — ``n`` surface samples of each to the nearest of ``8 n`` dense samples of
    the other (an upper bound of the point-to-surface distance, within about the dense
    samples' spacing)."""
    out = {}
    for name, src, dst in (("ab", moving_aligned, reference), ("ba", reference, moving_aligned)):
        d, _ = cKDTree(_samples(dst, 8 * n, seed + 7)).query(_samples(src, n, seed))
        out[name] = d
    worst = max(out.values(), key=lambda d: np.percentile(d, 95))
    return ShapeError(p95_m=float(np.percentile(worst, 95)), mean_m=float(worst.mean()), max_m=float(worst.max()))


def check_external_variant(path: str | Path, reference: trimesh.Trimesh, diameter: float,
                           tolerance: float = DEFAULT_TOLERANCE) -> VariantCheck:
    """Align one external variant and check its shape (``diameter``: the catalog model's,
    m; ``tolerance``: largest accepted p95 surface distance / diameter). Never raises for a
    bad file: ``accepted`` False with a ``reason``."""
    try:
        _, mesh = load_variant_scene(path)
        T, _ = align_similarity(mesh, reference)
    except InputError as e:
        return VariantCheck(path=str(path), accepted=False, reason=str(e))
    aligned = mesh.copy()
    aligned.apply_transform(T)
    err = shape_error(aligned, reference)
    relative = err.p95_m / max(float(diameter), 1e-9)
    err = replace(err, relative=relative)
    accepted = relative <= float(tolerance)
    reason = None if accepted else (
        f"not the same shape as the catalog model: surface distance p95 {err.p95_m * 1000:.2f} mm "
        f"= {relative:.3f} x diameter > tolerance {float(tolerance):.3f}")
    return VariantCheck(path=str(path), accepted=accepted, T_canonical_variant=T.tolist(),
                        scale=float(np.cbrt(abs(np.linalg.det(T[:3, :3])))), error=err, reason=reason)


def aligned_variant_scene(path: str | Path, T_canonical_variant) -> trimesh.Scene:
    """The variant's textured parts moved into the catalog model's canonical frame."""
    parts, _ = load_variant_scene(path)
    T = np.asarray(T_canonical_variant, dtype=np.float64)
    scene = trimesh.Scene()
    for k, p in enumerate(parts):
        g = p.copy()
        g.apply_transform(T)
        scene.add_geometry(g, geom_name=f"part_{k}")
    return scene
