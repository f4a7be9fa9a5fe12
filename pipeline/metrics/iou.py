"""Exact 3D IoU of oriented boxes, vectorized, and its symmetry-aware maximum.

Boxes are ``size (3,)`` full extents and ``T (4, 4)`` the pose of the box centre (the
canonical frame of poseforge has its origin at the bounding-box centre, so ``T`` is the
object pose). Units are whatever the inputs use; IoU is unit-free.

Method (exact up to float64 rounding): the intersection of two boxes is the convex
polyhedron bounded by their 12 half-spaces ``n_i . x <= d_i``. By the divergence theorem
its volume is ``1/3 sum_f d_f A_f`` over the face planes, and each face area is, in 2D,
``1/2 sum_k c_fk L_fk`` over its edges (``c_fk``: distance of the edge line from the
foot point ``d_f n_f``; ``L_fk``: edge length). Every edge lies on the line where two
planes meet, so the volume is a sum over the 60 non-parallel plane pairs of
``L (2 d_f d_k - G (d_f^2 + d_k^2)) / (6 |n_f x n_k|)`` (``G = n_f . n_k``), where ``L``
is the length of that line inside the other 8 half-spaces -- a 1D interval clip. Fixed
array shapes, no polygon bookkeeping: tens of thousands of pairs per call.

Degenerate contact is the hard part (identical, touching or axis-aligned boxes share
planes). Nearly parallel planes are evaluated in a cancellation-free form; planes that
coincide within 1e-8 of the scene scale are treated as one: a face of the second box
lying on a face of the first with the same orientation is dropped (else it would count
twice), and a slab never bounds a line lying on one of its planes. The remaining
degeneracy -- three distinct planes through one line, as when an edge rests exactly on a
face -- is re-evaluated with the second box moved by 1e-9 of the scene scale, which
changes the volume by at most 1e-9 x its surface area. What is left are the tolerances
themselves: two nearly identical boxes (a float32 copy of a pose) can be off by ~1e-8 x
area / volume in IoU (worst seen 1e-7). Tests check the volume against manifold3d's
exact Boolean intersection on random, grid-snapped and nearly aligned boxes, against
Monte Carlo, and IoU against scipy's halfspace intersection on float32-rounded poses.

The formulas need rigid poses: they take B's axes for unit, orthogonal face normals.
Rotations are therefore snapped to the nearest rotation first
(:func:`pipeline.core.frames.nearest_rotation`; a no-op for float64 rotations). A float32
rotation, orthonormal only to ~5e-8, otherwise breaks the cancellation-free forms for
nearly parallel planes -- ``1 - G = |u|^2 / (1 + |G|)`` holds for unit normals only --
and a float32 copy of a box scored as low as 0 against itself.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..core.frames import nearest_rotation
from ..core.symmetry import Symmetry, axis_rotation, from_bop, parse_symmetry

# Tolerances in units of the larger box's largest half extent (every point of an
# intersection lies within 4 such units of the origin):
_PARALLEL = 1e-9  # |sin| below which two planes, or a plane and a line, count as parallel
_COINCIDE = 1e-8  # parallel planes closer than this (over the whole region) coincide
_TIE = 1e-8  # slack below which a parallel plane passes through a line
# The tie re-evaluation moves B by this much: its error is first order in the step
# (at most 1e-9 x the surface area), and 1e-9 still dwarfs the rounding (~1e-16) that
# would otherwise decide on which side of the third plane a line falls. (A 1e-7 step put
# nearly identical boxes, e.g. a float32 pose of the GT, up to 1e-6 off in IoU.)
_NUDGE = 1e-9 * np.array([0.5773502691896258, 0.3183098861837907, 0.7522527780636751])
_CHUNK = 512  # pairs per kernel call: its (60, chunk) arrays stay in L2 cache


def _line_tables():
    """Static tables: the 60 lines (non-parallel plane pairs) and, for each, the 4 slabs
    (pairs of opposite planes) that bound it.

    Planes 0..5 are box A's ``+x, -x, +y, -y, +z, -z`` faces, 6..11 box B's; slab ``j``
    (0..5) is the pair of planes ``2j, 2j+1``. A line's own two slabs are left out: it
    lies on one face of each, and the opposite face is parallel to it.
    """
    lines = np.array([(f, k) for f in range(12) for k in range(f + 1, 12) if f // 2 != k // 2])
    slab_mask = np.ones((len(lines), 6), bool)
    slab_mask[np.arange(len(lines)), lines[:, 0] // 2] = False
    slab_mask[np.arange(len(lines)), lines[:, 1] // 2] = False
    return lines[:, 0], lines[:, 1], slab_mask


_LF, _LK, _SLAB_MASK = _line_tables()


def _intersection_volume_aligned(half_a, half_b, R_ab, c_ab, nudge: bool = False):
    """Volume ``(P,)`` of box A (axis-aligned at the origin) ∩ box B (axes ``R_ab (P, 3, 3)``,
    centre ``c_ab (P, 3)``), in A's frame, scaled so that sizes are O(1).

    Arrays are laid out with the pair index last so every step is a long vector op.
    Nearly parallel planes are handled in a cancellation-free form (``1 - G`` from
    ``|n_k - n_f|^2 / 2``), so only exactly degenerate contacts need the rules below.
    """
    P = len(half_a)
    if nudge:
        c_ab = c_ab + _NUDGE
    ha, hb = half_a.T, half_b.T  # (3, P)
    Rt = np.ascontiguousarray(R_ab.transpose(1, 2, 0))  # (3, 3, P): Rt[i, j] = R_ab[:, i, j]
    c = np.ascontiguousarray(c_ab.T)  # (3, P)
    # Planes: normals (12, 3, P), offsets (12, P); B's axes are the columns of R_ab.
    N = np.zeros((12, 3, P))
    for i in range(3):
        N[2 * i, i] = 1.0
        N[2 * i + 1, i] = -1.0
        N[6 + 2 * i] = Rt[:, i]
        N[7 + 2 * i] = -Rt[:, i]
    cb = (Rt * c[:, None, :]).sum(axis=0)  # (3, P): centre of B along B's axes
    D = np.empty((12, P))
    D[0:6:2], D[1:6:2] = ha, ha
    D[6::2], D[7::2] = hb + cb, hb - cb

    # Parallel A axis i / B axis j: |e_i x r_j| from the other two components (accurate
    # for tiny angles, unlike sqrt(1 - G^2)).
    par_ab = np.empty((3, 3, P), bool)
    sgn = np.sign(Rt)
    for i in range(3):
        par_ab[i] = np.hypot(Rt[(i + 1) % 3], Rt[(i + 2) % 3]) < _PARALLEL
    # coinc[plane, slab]: the plane lies on a boundary of the other box's slab. Such a slab
    # does not bound lines on that plane (they run along its boundary); a B face on an A
    # face of the same orientation is dropped, or the shared face would count twice.
    coinc = np.zeros((12, 6, P), bool)
    face = np.ones((12, P), bool)
    for i in range(3):
        for j in range(3):
            for s_a, f in ((1.0, 2 * i), (-1.0, 2 * i + 1)):  # A plane f on B slab j
                x = sgn[i, j] * s_a * ha[i] - cb[j]
                coinc[f, 3 + j] = par_ab[i, j] & (np.abs(np.abs(x) - hb[j]) < _COINCIDE)
            for k in (6 + 2 * j, 7 + 2 * j):  # B plane k on A slab i
                coinc[k, i] = par_ab[i, j] & (np.abs(np.abs(D[k]) - ha[i]) < _COINCIDE)
                face[k] &= ~(par_ab[i, j] & (np.abs(D[k] - ha[i]) < _COINCIDE))

    nf, nk = N[_LF], N[_LK]  # (60, 3, P)
    df, dk = D[_LF], D[_LK]  # (60, P)
    u = np.stack([
        nf[:, 1] * nk[:, 2] - nf[:, 2] * nk[:, 1],
        nf[:, 2] * nk[:, 0] - nf[:, 0] * nk[:, 2],
        nf[:, 0] * nk[:, 1] - nf[:, 1] * nk[:, 0],
    ], axis=1)
    su = np.sqrt(u[:, 0] ** 2 + u[:, 1] ** 2 + u[:, 2] ** 2)
    is_line = su > _PARALLEL
    inv_su = 1.0 / np.where(is_line, su, 1.0)
    uhat = u * inv_su[:, None]
    # With sigma = sign(G), 1 - sigma G = |u|^2 / (1 + |G|): exact for nearly (anti)parallel
    # planes, where 1 - |G| itself would cancel.
    G = nf[:, 0] * nk[:, 0] + nf[:, 1] * nk[:, 1] + nf[:, 2] * nk[:, 2]
    sigma = np.where(G >= 0.0, 1.0, -1.0)
    omg = su * su / (1.0 + np.abs(G))
    # Point of the line: foot point on f plus the in-plane offset c along mhat, where
    # c = (d_k - d_f G) / |u| (written without cancellation) and mhat = (n_k - G n_f) / |u|.
    cc = (dk - sigma * df + sigma * df * omg) * inv_su
    mhat = (nk - G[:, None] * nf) * inv_su[:, None]
    p = df[:, None] * nf + cc[:, None] * mhat
    # 2 d_f d_k - G (d_f^2 + d_k^2) = sigma (omg (d_f^2 + d_k^2) - (d_k - sigma d_f)^2)
    weight = sigma * (omg * (df * df + dk * dk) - (dk - sigma * df) ** 2)

    # Each slab |x_j + v_j t| <= h_j (A's axes, then B's) bounds the line p + t uhat. A
    # line's own two slabs, and slabs a plane of the line lies on, hold with zero slack:
    # they are left out (they cannot bound it).
    nonbinding = (coinc[_LF] | coinc[_LK]) if coinc.any() else None  # (60, 6, P)
    pc0, pc1, pc2 = p[:, 0] - c[0], p[:, 1] - c[1], p[:, 2] - c[2]
    lo = np.full((60, P), -np.inf)
    hi = np.full((60, P), np.inf)
    ties = np.zeros((60, P), bool)
    for j in range(6):
        if j < 3:
            x, v, h = p[:, j], uhat[:, j], ha[j]
        else:
            r = Rt[:, j - 3]  # (3, P)
            x = pc0 * r[0] + pc1 * r[1] + pc2 * r[2]
            v = uhat[:, 0] * r[0] + uhat[:, 1] * r[1] + uhat[:, 2] * r[2]
            h = hb[j - 3]
        skip = ~_SLAB_MASK[:, j:j + 1] if nonbinding is None else nonbinding[:, j] | ~_SLAB_MASK[:, j:j + 1]
        x = np.where(skip, 0.0, x)  # centred: a skipped slab never bounds
        par = np.abs(v) < _PARALLEL
        # A parallel slab (v -> 1e-200) gives the whole line when |x| < h and an empty
        # interval when |x| > h; |x| = h is a third plane through the line (below).
        ninv = np.divide(-1.0, np.where(par, 1e-200, v))
        centre = x * ninv
        width = h * np.abs(ninv)
        np.maximum(lo, centre - width, out=lo)
        np.minimum(hi, centre + width, out=hi)
        ties |= par & (np.abs(h - np.abs(x)) < _TIE)
    use = is_line & face[_LF] & face[_LK]
    length = np.where(use, np.maximum(hi - lo, 0.0), 0.0)
    vol = (length * weight * (inv_su / 6.0)).sum(axis=0)

    if nudge:
        return vol
    # Three distinct planes through one line: evaluated again with B nudged by 1e-9
    # (scaled units), which changes the volume by at most 1e-9 x its surface area.
    tie = (ties & is_line & face[_LF] & face[_LK] & (hi - lo > 0)).any(axis=0)
    if tie.any():
        vol = vol.copy()
        vol[tie] = _intersection_volume_aligned(half_a[tie], half_b[tie], R_ab[tie], c_ab[tie], nudge=True)
    return vol


def _rigid(T) -> np.ndarray:
    """Box poses ``(..., 4, 4)`` as float64 with each rotation snapped to the nearest one."""
    T = np.asarray(T, np.float64)
    R = nearest_rotation(T[..., :3, :3])
    if np.array_equal(R, T[..., :3, :3]):
        return T
    T = T.copy()
    T[..., :3, :3] = R
    return T


def box_intersection_volume(size_a, T_a, size_b, T_b) -> np.ndarray:
    """Exact intersection volume of oriented boxes, broadcast over leading dimensions.

    ``size_a, size_b: (..., 3)`` full extents; ``T_a, T_b: (..., 4, 4)`` box-centre poses
    (rigid; rotations are snapped to the nearest rotation, see the module docstring).
    Returns ``(...)`` volume in the cube of the input unit.
    """
    size_a, size_b = np.asarray(size_a, np.float64), np.asarray(size_b, np.float64)
    T_a, T_b = _rigid(T_a), _rigid(T_b)
    shape = np.broadcast_shapes(size_a.shape[:-1], size_b.shape[:-1], T_a.shape[:-2], T_b.shape[:-2])
    sa = np.broadcast_to(size_a, shape + (3,)).reshape(-1, 3)
    sb = np.broadcast_to(size_b, shape + (3,)).reshape(-1, 3)
    Ta = np.broadcast_to(T_a, shape + (4, 4)).reshape(-1, 4, 4)
    Tb = np.broadcast_to(T_b, shape + (4, 4)).reshape(-1, 4, 4)
    out = np.zeros(len(sa))
    # B in A's frame, for all pairs at once; only the kernel runs in cache-sized chunks.
    Ra = Ta[:, :3, :3]
    R_ab = np.swapaxes(Ra, 1, 2) @ Tb[:, :3, :3]
    c_ab = np.einsum("pji,pj->pi", Ra, Tb[:, :3, 3] - Ta[:, :3, 3])
    ha, hb = 0.5 * np.abs(sa), 0.5 * np.abs(sb)
    scale = np.maximum(ha.max(axis=1), hb.max(axis=1))
    scale = np.where(scale > 0, scale, 1.0)
    # Disjoint bounding spheres: nothing to clip.
    near = np.nonzero(np.linalg.norm(c_ab, axis=1) <= np.linalg.norm(ha, axis=1) + np.linalg.norm(hb, axis=1))[0]
    inv = 1.0 / scale[near, None]
    ha_n, hb_n, c_n, R_n = ha[near] * inv, hb[near] * inv, c_ab[near] * inv, R_ab[near]
    for s in range(0, len(near), _CHUNK):
        e = s + _CHUNK
        vol = _intersection_volume_aligned(ha_n[s:e], hb_n[s:e], R_n[s:e], c_n[s:e])
        out[near[s:e]] = np.maximum(vol, 0.0) * scale[near[s:e]] ** 3
    return out.reshape(shape)


def iou_3d_batch(size_a, T_a, size_b, T_b) -> np.ndarray:
    """Exact IoU of oriented boxes, broadcast over leading dimensions (no symmetry).

    ``size_*: (..., 3)`` full extents; ``T_*: (..., 4, 4)`` box-centre poses. Returns
    ``(...)`` in [0, 1]; 0 where the union has no volume.
    """
    size_a, size_b = np.abs(np.asarray(size_a, np.float64)), np.abs(np.asarray(size_b, np.float64))
    inter = box_intersection_volume(size_a, T_a, size_b, T_b)
    union = np.prod(size_a, axis=-1) + np.prod(size_b, axis=-1) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return np.clip(iou, 0.0, 1.0)


#: Continuous-axis search: a coarse scan over half a turn, then local refinements.
CONTINUOUS_COARSE_STEPS = 36  # 5° over the 180° period of a box
CONTINUOUS_REFINE_ROUNDS = 6  # each divides the spacing by 4: final spacing 5°/4096 ≈ 0.0012°


def _rot4(R: np.ndarray) -> np.ndarray:
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., 3, 3] = 1.0
    return T


def _axis_rotations(axis: str, angles: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` by ``angles (...)`` radians about canonical ``axis``."""
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(angles), np.sin(angles)
    R = np.zeros(np.shape(angles) + (3, 3))
    R[..., i, i] = 1.0
    R[..., j, j], R[..., j, k] = c, -s
    R[..., k, j], R[..., k, k] = s, c
    return R


def _box_coset_representatives(group: np.ndarray) -> np.ndarray:
    """Elements of a rotation group ``(n, 3, 3)`` up to the box's own 180° flips, which
    leave any box unchanged."""
    flips = [np.eye(3)] + [axis_rotation(a, np.pi) for a in "xyz"]
    reps: list = []
    for S in group:
        if not any(np.allclose(S @ F, r, atol=1e-9) for r in reps for F in flips):
            reps.append(S)
    return np.array(reps)


_BOX_FLIPS = np.array([np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])])


def _twist_angles(axis: str, R_g: np.ndarray, R_e: np.ndarray) -> np.ndarray:
    """Angles ``(n, 4)`` radians of the rotations about canonical ``axis`` nearest to
    ``R_gᵀ R_e F`` for the box's four 180° flips ``F`` (``R_g, R_e: (n, 3, 3)``): where
    the GT re-posed by the axis symmetry meets the estimate, when it does."""
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    Q = (np.swapaxes(R_g, 1, 2) @ R_e)[:, None] @ _BOX_FLIPS[None]  # (n, 4, 3, 3)
    # The (j, k) block of a rotation about the axis is [[c, -s], [s, c]]: the angle of the
    # nearest 2D rotation to Q's block.
    return np.arctan2(Q[..., k, j] - Q[..., j, k], Q[..., j, j] + Q[..., k, k])


def iou_3d_symmetric_batch(
    size_e, T_e, size_g, T_g, symmetry: str | Symmetry | Mapping | None = None
) -> np.ndarray:
    """Symmetry-aware IoU ``(n,)``: the best IoU over the GT object's symmetry group.

    ``size_e, size_g: (n, 3)``; ``T_e, T_g: (n, 4, 4)``; ``symmetry``: one label for all
    pairs (see :mod:`pipeline.core.symmetry`) or a BOP ``models_info`` entry (read with
    :func:`pipeline.core.symmetry.from_bop`). The GT box is re-posed as ``T_g @ S``:

    * discrete groups: the maximum over the group, exact (elements that only flip a box
      onto itself are skipped);
    * one continuous axis (cone, cylinder): the maximum over rotations about that axis,
      found by a 5° scan of the 180° period followed by six 4x local refinements (final
      spacing 0.0012°, 2.1e-5 rad; 94 IoU evaluations per pair). IoU is Lipschitz in the
      angle with constant ``L <= 2 * area(box_g) * r / max(vol)`` (``r``: half-diagonal;
      about 12 for a 6x12x6 cm can), so the result is within ``L * 1.1e-5`` (~1e-4) of the
      maximum of the basin the scan found; tests check it against a dense 0.05° scan.
      The scan also tries the estimate's own twist about the axis (one angle for each of
      the box's 180° flips), so an estimate that is the GT turned about its axis scores
      exactly, not within the scan's resolution;
    * ``sphere``: every rotation is a symmetry; the GT box is oriented like the estimate
      (best of the 24 axis permutations), exact when the GT box is a cube.
    """
    size_e, size_g = np.asarray(size_e, np.float64), np.asarray(size_g, np.float64)
    T_e, T_g = _rigid(T_e), _rigid(T_g)  # once here, not in each of the group's evaluations
    if isinstance(symmetry, Mapping) and any(k.startswith("symmetries_") or k == "diameter" for k in symmetry):
        sym = from_bop(symmetry)
    else:
        sym = parse_symmetry(symmetry)
    if sym.is_none:
        return iou_3d_batch(size_e, T_e, size_g, T_g)
    cont = sym.continuous_axes
    if len(cont) >= 2:
        cube_group = parse_symmetry("cube").discrete_group()
        T_al = T_g.copy()
        best = np.zeros(len(size_e))
        rel = np.swapaxes(T_g[:, :3, :3], 1, 2) @ T_e[:, :3, :3]  # estimate axes in the GT frame
        for P in cube_group:
            T_al[:, :3, :3] = T_g[:, :3, :3] @ rel @ P
            best = np.maximum(best, iou_3d_batch(size_e, T_e, size_g, T_al))
        return best
    if not cont:
        best = np.zeros(len(size_e))
        for S in _box_coset_representatives(sym.discrete_group()):
            best = np.maximum(best, iou_3d_batch(size_e, T_e, size_g, T_g @ _rot4(S)))
        return best
    axis = cont[0]
    n = len(size_e)
    coarse = np.tile(np.arange(CONTINUOUS_COARSE_STEPS) * (np.pi / CONTINUOUS_COARSE_STEPS), (n, 1))
    angles = np.concatenate([coarse, _twist_angles(axis, T_g[:, :3, :3], T_e[:, :3, :3])], axis=1)
    spacing = np.pi / CONTINUOUS_COARSE_STEPS
    best_val = np.full(n, -1.0)
    best_ang = np.zeros(n)
    for _ in range(CONTINUOUS_REFINE_ROUNDS + 1):
        k = angles.shape[1]
        Rs = _axis_rotations(axis, angles)  # (n, k, 3, 3)
        Tg = np.repeat(T_g[:, None], k, axis=1) @ _rot4(Rs)
        vals = iou_3d_batch(np.repeat(size_e[:, None], k, 1), np.repeat(T_e[:, None], k, 1), np.repeat(size_g[:, None], k, 1), Tg)
        idx = vals.argmax(axis=1)
        v = vals[np.arange(n), idx]
        better = v > best_val
        best_val = np.where(better, v, best_val)
        best_ang = np.where(better, angles[np.arange(n), idx], best_ang)
        spacing /= 4.0
        angles = best_ang[:, None] + np.arange(-4, 5)[None, :] * spacing
    return np.clip(best_val, 0.0, 1.0)


def iou_3d(size_a, T_a, size_b, T_b, symmetry: str | Symmetry | Mapping | None = None) -> float:
    """Exact IoU of two oriented boxes.

    ``size_a, size_b: (3,)`` full extents; ``T_a, T_b: (4, 4)`` box-centre poses (``a`` the
    estimate, ``b`` the ground truth when ``symmetry`` is given: the label of the GT
    object, see :func:`iou_3d_symmetric_batch`). Returns a float in [0, 1].
    """
    if symmetry is None:
        return float(iou_3d_batch(size_a, T_a, size_b, T_b))
    return float(
        iou_3d_symmetric_batch(
            np.asarray(size_a, float)[None], np.asarray(T_a, float)[None], np.asarray(size_b, float)[None],
            np.asarray(T_b, float)[None], symmetry,
        )[0]
    )
