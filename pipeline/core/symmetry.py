"""Symmetry labels: the per-axis form and its exact mapping onto BOP.

A label gives, for each canonical axis ``x`` (forward), ``y`` (up) and ``z``, the
rotational symmetry about it: ``none``, ``half`` (180°), ``quarter`` (90°) or
``any`` (continuous). Standard names cover the common cases and ObjaversePose's
four classes (none, 180°, 90°, continuous about the up axis):

============== ======================================== ===========================
name           per axis                                 example
============== ======================================== ===========================
``none``       —                                        mug with a handle
``y-half``     y: half                                  box with a 180°-printed lid
``y-quarter``  y: quarter                               square prism, one cap
``y-cone``     y: any                                   bottle, cone, lamp
``y-cylinder`` y: any, x: half (z: half implied)        can, plain cylinder
``box``        x, y, z: half                            plain box, distinct sides
``cube``       x, y, z: quarter                         plain cube
``sphere``     x, y, z: any                             ball
============== ======================================== ===========================

Axis prefixes other than ``y`` work the same way (``x-half``, ``z-cone`` ...); any
other combination is written ``"x-half+y-quarter"``. Labels are normalized to the
group they generate (``x-half+y-half`` is ``box``; ``y-any+x-half`` is
``y-cylinder``), so equal groups have equal names.

All symmetry axes pass through the canonical origin: the centroid is a fixed point
of every symmetry of the object, so BOP's ``symmetries_discrete`` have zero
translation and ``symmetries_continuous`` have zero offset.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np

AXES = ("x", "y", "z")
ORDERS = ("none", "half", "quarter", "any")
_ORDER_RANK = {name: i for i, name in enumerate(ORDERS)}
_AXIS_VECTORS = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}

_STANDARD = {
    "none": {},
    "box": {"x": "half", "y": "half", "z": "half"},
    "cube": {"x": "quarter", "y": "quarter", "z": "quarter"},
    "sphere": {"x": "any", "y": "any", "z": "any"},
}


class SymmetryError(ValueError):
    """A symmetry label that cannot be parsed."""


def axis_rotation(axis: str | np.ndarray, angle: float) -> np.ndarray:
    """Rotation ``(3, 3)`` by ``angle`` radians about ``axis`` ('x'/'y'/'z' or a unit vector)."""
    a = _AXIS_VECTORS[axis] if isinstance(axis, str) else np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = a
    C = 1.0 - c
    return np.array(
        [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
         [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
         [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]
    )


def _close_group(generators: Iterable[np.ndarray]) -> np.ndarray:
    """Closure of a finite rotation group ``(n, 3, 3)``, identity first, rounded to exact values."""
    elems = [np.eye(3)]
    gens = [np.round(g, 12) for g in generators]
    frontier = list(elems)
    while frontier:
        new = []
        for a in frontier:
            for g in gens:
                b = np.round(g @ a, 12)
                if not any(np.allclose(b, e, atol=1e-9) for e in elems):
                    elems.append(b)
                    new.append(b)
        frontier = new
        if len(elems) > 64:
            raise SymmetryError("discrete symmetry group larger than expected")
    return np.array(elems)


@dataclass(frozen=True)
class Symmetry:
    """Per-axis symmetry of a canonical object. Immutable and normalized: build it with
    :func:`parse_symmetry` (or :meth:`from_axes`), which closes the group."""

    x: str = "none"
    y: str = "none"
    z: str = "none"

    @classmethod
    def from_axes(cls, axes: Mapping[str, str]) -> Symmetry:
        for k, v in axes.items():
            if k not in AXES:
                raise SymmetryError(f"unknown axis {k!r} (expected x, y or z)")
            if v not in ORDERS:
                raise SymmetryError(f"unknown order {v!r} for axis {k} (expected one of {', '.join(ORDERS)})")
        return _normalize(tuple(axes.get(a, "none") for a in AXES))

    @property
    def axes(self) -> dict:
        return {"x": self.x, "y": self.y, "z": self.z}

    @property
    def continuous_axes(self) -> list[str]:
        return [a for a in AXES if self.axes[a] == "any"]

    @property
    def is_none(self) -> bool:
        return self.x == self.y == self.z == "none"

    @property
    def name(self) -> str:
        for name, axes in _STANDARD.items():
            if self.axes == {a: axes.get(a, "none") for a in AXES}:
                return name
        cont = self.continuous_axes
        if len(cont) == 1:
            a = cont[0]
            others = [b for b in AXES if b != a]
            if all(self.axes[b] == "none" for b in others):
                return f"{a}-cone"
            if all(self.axes[b] == "half" for b in others):
                return f"{a}-cylinder"
        active = [a for a in AXES if self.axes[a] != "none"]
        if len(active) == 1:
            a = active[0]
            return f"{a}-{self.axes[a]}"
        return "+".join(f"{a}-{self.axes[a]}" for a in active)

    def __str__(self) -> str:  # the label as written in catalogs and CLIs
        return self.name

    @property
    def order_about(self) -> dict:
        """Number of distinct rotations about each axis: 1, 2, 4 or ``inf``."""
        return {a: {"none": 1, "half": 2, "quarter": 4, "any": float("inf")}[self.axes[a]] for a in AXES}

    def discrete_group(self) -> np.ndarray:
        """The finite part of the group ``(n, 3, 3)``, identity first.

        For labels without continuous axes this is the whole symmetry group. With one
        continuous axis it is the finite set of flips that combine with the rotations
        about that axis (e.g. ``[I, Rx(180°)]`` for ``y-cylinder``).
        """
        cont = self.continuous_axes
        if len(cont) == 1:
            a = cont[0]
            flips = [b for b in AXES if b != a and self.axes[b] == "half"]
            # One flip perpendicular to the axis; the others are that flip times a turn.
            return _discrete_group(*("half" if b == flips[0] else "none" for b in AXES)) if flips else _discrete_group("none", "none", "none")
        return _discrete_group(self.x, self.y, self.z)

    def group(self, max_step: float = 0.01) -> np.ndarray:
        """All symmetry rotations ``(n, 3, 3)``, identity first; each continuous axis is
        discretized as BOP does it (see :func:`_continuous_samples`)."""
        disc = self.discrete_group()
        cont = self.continuous_axes
        if not cont:
            return disc
        out = []
        steps = [_continuous_samples(max_step)] * len(cont)
        if len(cont) == 1:
            for ang in steps[0]:
                Rc = axis_rotation(cont[0], ang)
                for D in disc:
                    out.append(Rc @ D)
        else:
            # sphere: every rotation is a symmetry. A dense SO(3) grid at BOP's step would
            # have ~10^7 elements, so Euler angles are sampled 12 per turn (30°). Metrics
            # that can treat ``sphere`` analytically (rotation error 0, ADD-S-like errors).
            coarse = _continuous_samples(max(max_step, np.pi / 12))
            for ax in coarse:
                for ay in coarse:
                    for az in coarse:
                        out.append(axis_rotation("z", az) @ axis_rotation("y", ay) @ axis_rotation("x", ax))
        return np.array(out)

    def to_bop(self) -> dict:
        """BOP ``models_info.json`` fields for this symmetry (lengths in mm).

        Returns ``{"symmetries_discrete": [16 floats row-major], ...,
        "symmetries_continuous": [{"axis": [3], "offset": [3]}]}`` with the identity
        left out; keys whose lists are empty are omitted, as in BOP's own files.
        """
        out: dict = {}
        disc = [D for D in self.discrete_group()[1:]]
        if disc:
            out["symmetries_discrete"] = [
                [float(v) for v in np.vstack([np.hstack([D, np.zeros((3, 1))]), [0, 0, 0, 1]]).reshape(-1)]
                for D in disc
            ]
        cont = self.continuous_axes
        if cont:
            out["symmetries_continuous"] = [
                {"axis": [float(v) for v in _AXIS_VECTORS[a]], "offset": [0.0, 0.0, 0.0]} for a in cont
            ]
        return out


def _continuous_samples(max_step: float) -> np.ndarray:
    """Angles for a continuous axis, BOP's recipe (bop_toolkit ``get_symmetry_transformations``):
    ``n = ceil(pi / max_step)`` samples over the full turn, so the spacing is ``2 pi / n``
    (about twice ``max_step``; 315 samples for 0.01 rad). Kept for comparability with
    published BOP numbers."""
    n = int(np.ceil(np.pi / max_step))
    return np.arange(n) * (2.0 * np.pi / n)


@cache
def _discrete_group(x: str, y: str, z: str) -> np.ndarray:
    gens = []
    for axis, order in zip(AXES, (x, y, z)):
        if order == "half":
            gens.append(axis_rotation(axis, np.pi))
        elif order == "quarter":
            gens.append(axis_rotation(axis, np.pi / 2))
    group = _close_group(gens)
    group.setflags(write=False)
    return group


def _normalize(orders: tuple) -> Symmetry:
    """Close the group generated by per-axis orders and read back each axis' order."""
    cont = [a for a, o in zip(AXES, orders) if o == "any"]
    if len(cont) >= 2:
        return Symmetry("any", "any", "any")
    discrete = tuple("none" if o == "any" else o for o in orders)
    if len(cont) == 1:
        a = cont[0]
        # A quarter turn about a perpendicular axis carries the continuous axis onto
        # another one: two continuous axes generate every rotation.
        if any(o == "quarter" for b, o in zip(AXES, discrete) if b != a):
            return Symmetry("any", "any", "any")
        # A flip about any axis perpendicular to the continuous one makes all of them flips.
        if any(o != "none" for b, o in zip(AXES, discrete) if b != a):
            full = {b: "half" for b in AXES}
            full[a] = "any"
            return Symmetry(full["x"], full["y"], full["z"])
        full = {b: "none" for b in AXES}
        full[a] = "any"
        return Symmetry(full["x"], full["y"], full["z"])
    group = _discrete_group(*discrete)
    result = {}
    for a in AXES:
        result[a] = "none"
        if any(np.allclose(G, axis_rotation(a, np.pi / 2), atol=1e-9) for G in group):
            result[a] = "quarter"
        elif any(np.allclose(G, axis_rotation(a, np.pi), atol=1e-9) for G in group):
            result[a] = "half"
    sym = Symmetry(result["x"], result["y"], result["z"])
    if len(sym.discrete_group()) != len(group):
        raise SymmetryError(
            f"the group generated by {dict(zip(AXES, orders))} is not expressible per axis"
        )
    return sym


def parse_symmetry(label: str | Mapping[str, str] | Symmetry | None) -> Symmetry:
    """A symmetry from a name (``"y-cone"``), a ``+``-joined per-axis form
    (``"x-half+y-quarter"``), a mapping (``{"y": "any"}``) or a :class:`Symmetry`.
    ``None`` and ``""`` mean ``none``."""
    if isinstance(label, Symmetry):
        return label
    if label is None or label == "":
        return Symmetry()
    if isinstance(label, Mapping):
        return Symmetry.from_axes(label)
    if not isinstance(label, str):
        raise SymmetryError(f"symmetry label must be a string or mapping, not {type(label).__name__}")
    text = label.strip().lower()
    if text in _STANDARD:
        return Symmetry.from_axes(_STANDARD[text])
    axes: dict = {}
    for part in text.split("+"):
        axis, sep, kind = part.strip().partition("-")
        if not sep or axis not in AXES:
            raise SymmetryError(f"cannot parse symmetry label {label!r} (e.g. none, y-half, y-quarter, y-cone, y-cylinder, box, cube)")
        if kind == "cylinder":
            axes[axis] = "any"
            other = next(b for b in AXES if b != axis)
            axes[other] = _max_order(axes.get(other, "none"), "half")
            continue
        order = {"cone": "any", "half": "half", "quarter": "quarter", "any": "any", "none": "none"}.get(kind)
        if order is None:
            raise SymmetryError(f"unknown symmetry {kind!r} in label {label!r} (expected half, quarter, cone or cylinder)")
        axes[axis] = _max_order(axes.get(axis, "none"), order)
    return Symmetry.from_axes(axes)


def _max_order(a: str, b: str) -> str:
    return a if _ORDER_RANK[a] >= _ORDER_RANK[b] else b


def from_bop(model_info: Mapping, atol: float = 1e-3) -> Symmetry:
    """Best-effort label for a BOP ``models_info`` entry (rotations only, translation
    ignored). Metrics never need this: they use the BOP transforms themselves
    (:func:`pipeline.metrics.symmetry_transforms`); it serves reports and catalogs."""
    axes: dict = {}
    for sym in model_info.get("symmetries_continuous", []) or []:
        a = np.asarray(sym["axis"], dtype=np.float64)
        a = a / np.linalg.norm(a)
        idx = int(np.argmax(np.abs(a)))
        if abs(abs(a[idx]) - 1.0) < atol:
            axes[AXES[idx]] = "any"
    for flat in model_info.get("symmetries_discrete", []) or []:
        R = np.asarray(flat, dtype=np.float64).reshape(4, 4)[:3, :3]
        for axis in AXES:
            for order, ang in (("quarter", np.pi / 2), ("quarter", -np.pi / 2), ("half", np.pi)):
                if np.allclose(R, axis_rotation(axis, ang), atol=atol):
                    axes[axis] = _max_order(axes.get(axis, "none"), order)
    return Symmetry.from_axes(axes)


STANDARD_NAMES = ("none", "y-half", "y-quarter", "y-cone", "y-cylinder", "box", "cube", "sphere")
