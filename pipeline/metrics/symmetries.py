"""Symmetry transforms in BOP's form, and the normalization metrics use.

Two sources of symmetry exist: BOP ``models_info.json`` entries (4x4 discrete
transforms in mm, continuous axes with offsets) and poseforge labels
(:mod:`pipeline.core.symmetry`, rotations about canonical axes through the origin). Errors
that are minima over a group (MSSD, MSPD, VSD's pose candidates) take the discretized
transforms; rotation error and IoU treat labelled continuous symmetry analytically.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..core.symmetry import Symmetry, axis_rotation, parse_symmetry

SymmetryLike = None | str | Symmetry | Mapping | Sequence | np.ndarray


def symmetry_transforms(model_info: Mapping, max_step: float = 0.01) -> np.ndarray:
    """All symmetry transforms of a BOP model ``(n, 4, 4)``, translations in the model's
    unit (mm for BOP files), identity first.

    Follows bop_toolkit's ``get_symmetry_transformations``: the identity and each
    ``symmetries_discrete`` entry, each combined with every sample of each
    ``symmetries_continuous`` axis, sampled at ``n = ceil(pi / max_step)`` angles over a
    full turn (spacing ``2 pi / n``; 315 samples for 0.01 rad, the first being the
    identity). A continuous axis rotates about ``offset``: ``t = offset - R offset``.
    """
    disc = [np.eye(4)]
    for flat in model_info.get("symmetries_discrete", []) or []:
        T = np.asarray(flat, dtype=np.float64).reshape(4, 4)
        disc.append(T)
    cont = []
    n_steps = int(np.ceil(np.pi / max_step))
    for i_sym, sym in enumerate(model_info.get("symmetries_continuous", []) or []):
        axis = np.asarray(sym["axis"], dtype=np.float64)
        offset = np.asarray(sym.get("offset", [0.0, 0.0, 0.0]), dtype=np.float64)
        # The identity sample is shared by all axes: keep it once.
        for i in range(0 if i_sym == 0 else 1, n_steps):
            R = axis_rotation(axis, i * 2.0 * np.pi / n_steps)
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = offset - R @ offset
            cont.append(T)
    if not cont:
        return np.array(disc)
    return np.array([C @ D for D in disc for C in cont])


def as_transforms(syms: SymmetryLike, max_step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Any accepted symmetry description → rotations ``(n, 3, 3)`` and translations
    ``(n, 3)``, identity included.

    ``syms``: ``None`` (identity only); a BOP ``models_info`` entry; a poseforge label or
    :class:`~pipeline.core.symmetry.Symmetry` (discretized with ``max_step``); an array
    ``(n, 4, 4)`` or ``(n, 3, 3)``; or a list of ``(R, t)`` pairs, of 4x4 matrices or of
    bop_toolkit ``{"R": ..., "t": ...}`` dicts.
    """
    if syms is None:
        return np.eye(3)[None], np.zeros((1, 3))
    if isinstance(syms, Mapping):
        T = symmetry_transforms(syms, max_step)
        return T[:, :3, :3].copy(), T[:, :3, 3].copy()
    if isinstance(syms, (str, Symmetry)):
        G = parse_symmetry(syms).group(max_step)
        return G.copy(), np.zeros((len(G), 3))
    if isinstance(syms, np.ndarray):
        if syms.ndim == 3 and syms.shape[1:] == (4, 4):
            return syms[:, :3, :3].astype(np.float64), syms[:, :3, 3].astype(np.float64)
        if syms.ndim == 3 and syms.shape[1:] == (3, 3):
            return syms.astype(np.float64), np.zeros((len(syms), 3))
        raise ValueError(f"symmetry array must be (n, 4, 4) or (n, 3, 3), not {syms.shape}")
    Rs, ts = [], []
    for s in syms:
        if isinstance(s, Mapping):
            R, t = s["R"], s["t"]
        elif isinstance(s, (tuple, list)) and len(s) == 2:
            R, t = s
        else:
            M = np.asarray(s, dtype=np.float64)
            R, t = (M[:3, :3], M[:3, 3]) if M.shape == (4, 4) else (M, np.zeros(3))
        Rs.append(np.asarray(R, dtype=np.float64).reshape(3, 3))
        ts.append(np.asarray(t, dtype=np.float64).reshape(3))
    if not Rs:
        return np.eye(3)[None], np.zeros((1, 3))
    return np.array(Rs), np.array(ts)


def continuous_structure(syms: SymmetryLike) -> tuple[str, np.ndarray | None, np.ndarray] | None:
    """The analytic form of a symmetry for rotation errors, or ``None`` when it is a
    plain finite set of transforms.

    Returns ``("sphere", None, flips)`` or ``("axis", axis (3,), flips (m, 3, 3))`` where
    every symmetry rotation is ``Rot(axis, angle) @ F`` for some flip ``F``;
    ``("finite", None, group)`` for a finite group given by label or model_info.
    """
    if syms is None:
        return ("finite", None, np.eye(3)[None])
    if isinstance(syms, (str, Symmetry)):
        s = parse_symmetry(syms)
        cont = s.continuous_axes
        if len(cont) >= 2:
            return ("sphere", None, np.eye(3)[None])
        if len(cont) == 1:
            axis = np.eye(3)["xyz".index(cont[0])]
            return ("axis", axis, s.discrete_group())
        return ("finite", None, s.discrete_group())
    if isinstance(syms, Mapping):
        disc = [np.eye(3)] + [
            np.asarray(f, dtype=np.float64).reshape(4, 4)[:3, :3] for f in syms.get("symmetries_discrete", []) or []
        ]
        cont_bop = syms.get("symmetries_continuous", []) or []
        if len(cont_bop) >= 2:
            return ("sphere", None, np.eye(3)[None])
        if len(cont_bop) == 1:
            a = np.asarray(cont_bop[0]["axis"], dtype=np.float64)
            return ("axis", a / np.linalg.norm(a), np.array(disc))
        return ("finite", None, np.array(disc))
    return None
