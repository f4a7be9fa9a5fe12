"""Held-out categories for co-alignment: members made from the real meshes of
``heldout_meshes.py`` (pybullet_data's assets, Blender's Suzanne), each member different.

A category is one held-out mesh put in its true canonical frame (forward +x, up +y, from
the hand labels of :data:`heldout_meshes.HELDOUT`); each member is that mesh stretched
along its canonical axes (each axis by a factor in :data:`STRETCH`), tapered along up
(horizontal scale varying linearly with height by up to :data:`TAPER` either way), then
turned by a random rotation (uniform on SO(3)) or, for the ``upright`` form, a random turn
about up only (a file that declares its up axis). The truth of a member is the rotation
``R_true (3, 3)`` from its file's axes to its canonical frame: the inverse of that turn.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from heldout_meshes import HELDOUT, HeldOut, native_mesh

#: Per-axis stretch range of the members (each canonical axis, independently).
STRETCH = (0.8, 1.25)
#: Largest taper: the horizontal scale changes by up to this fraction from bottom to top.
TAPER = 0.25

#: Two more held-out tall meshes of pybullet_data, labelled from depth renders of their
#: native axes (six views, as ``heldout_meshes.write_views``): the race car's traffic cone
#: (z up, a square foot under a round cone) and the Kiva warehouse pod (y up, bins on
#: all four sides, feet below).
EXTRA = (
    HeldOut("cone", "racecar/meshes/cone.obj", "z", (0, 0, 1), None, "tall", "y-quarter"),
    HeldOut("shelf", "kiva_shelf/meshes/pod_lowres.stl", "y", (0, 1, 0), None, "tall", None),
)

#: Held-out meshes that make a category: name → category.
CATEGORIES = {
    "duck": "duck", "bunny": "bunny", "mug": "mug", "teddy": "teddy_bear", "lego": "toy", "domino": "domino",
    "torus": "ring", "table": "table", "racecar": "car_(automobile)", "a1": "robot", "suzanne": "figurine",
    "cone": "traffic_cone", "shelf": "bookcase",
}
#: Categories whose members stand taller than wide (for the up-prior figures).
TALL = ("domino", "cone", "shelf")


def canonical_rotation(item: HeldOut) -> np.ndarray:
    """``(3, 3)`` native file axes → true canonical axes (rows: forward, up, side). Where
    the label leaves forward free (a symmetry makes it moot) the first native axis across
    up is forward."""
    up = np.asarray(item.up, dtype=np.float64)
    if item.forward is not None:
        fwd = np.asarray(item.forward, dtype=np.float64)
    else:
        fwd = next(e for e in np.eye(3) if abs(e @ up) < 0.5)
    fwd = fwd - (fwd @ up) * up
    fwd /= np.linalg.norm(fwd)
    return np.vstack([fwd, up, np.cross(fwd, up)])


def canonical_base(item: HeldOut, work: Path) -> trimesh.Trimesh:
    """The held-out mesh in its true canonical frame, box-centred, longest side 0.3 (m)."""
    native = native_mesh(item, work)
    v = np.asarray(native.vertices, dtype=np.float64) @ canonical_rotation(item).T
    v -= 0.5 * (v.min(axis=0) + v.max(axis=0))
    v *= 0.3 / np.ptp(v, axis=0).max()
    return trimesh.Trimesh(v, np.asarray(native.faces), process=False)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation ``(3, 3)`` uniform on SO(3) (a random unit quaternion)."""
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True)
class Member:
    """One member: ``mesh`` in its file's axes and ``R_true (3, 3)`` file axes → canonical."""

    mesh: trimesh.Trimesh
    R_true: np.ndarray


def deform(base: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    """``base`` (canonical frame) stretched per axis and tapered along up."""
    v = np.asarray(base.vertices, dtype=np.float64) * rng.uniform(*STRETCH, size=3)
    y = v[:, 1]
    h = (y - y.min()) / max(np.ptp(y), 1e-12) - 0.5
    taper = 1.0 + rng.uniform(-TAPER, TAPER) * h
    v[:, 0] *= taper
    v[:, 2] *= taper
    return trimesh.Trimesh(v, np.asarray(base.faces), process=False)


def make_member(base: trimesh.Trimesh, rng: np.random.Generator, upright: bool = False,
                exact: bool = False) -> Member:
    """A deformed (unless ``exact``) and turned copy of ``base``; ``upright``: turned
    about up only, so the file's +y is still up."""
    shape = base if exact else deform(base, rng)
    if upright:
        a = rng.uniform(0.0, 2.0 * np.pi)
        Q = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    else:
        Q = random_rotation(rng)
    v = np.asarray(shape.vertices) @ Q.T + rng.uniform(-0.2, 0.2, size=3)
    return Member(trimesh.Trimesh(v, np.asarray(shape.faces), process=False), Q.T)


def heldout_item(name: str) -> HeldOut:
    return next(it for it in HELDOUT + EXTRA if it.name == name)


def up_is_right(up: np.ndarray, true_up: np.ndarray, symmetry: str | None, tol_deg: float = 10.0) -> bool:
    """Whether ``up (3,)`` is ``true_up (3,)`` within ``tol_deg``, or its reverse where a
    flip (a half turn about forward or side) is a symmetry of the label."""
    from pipeline.core.symmetry import parse_symmetry

    sym = parse_symmetry(symmetry or "none")
    err = float(np.degrees(np.arccos(np.clip(np.asarray(up) @ np.asarray(true_up), -1.0, 1.0))))
    flip = sym.name == "sphere" or sym.order_about["x"] >= 2 or sym.order_about["z"] >= 2
    return err < tol_deg or (flip and 180.0 - err < tol_deg)
