"""CC-Textures-like procedural PBR materials as plain parameter dicts.

The planner draws a preset and its parameters from the seed; the Blender executor
builds the node tree from this documentation and decides nothing random itself. A
material is a :class:`pipeline.scene.scene_spec.MaterialSpec` with ``kind="procedural"``,
``preset`` one of :data:`PRESET_NAMES` and ``params`` exactly the keys of
:data:`SCHEMA` ``[preset]`` (:func:`check_params` verifies a dict against it).

Conventions for every preset
----------------------------
* **Coordinates**: Texture Coordinate ``Object`` output (metres, the object's local
  frame), plus ``offset`` (3, metres), then multiplied by ``scale`` (features per
  metre) before entering the pattern textures (their own ``Scale`` socket = 1 unless
  stated). Surfaces of different size therefore show the same physical pattern size.
* **Colours** are *linear* RGB in [0, 1] (the executor passes them unchanged to
  Principled BSDF / Color Ramp sockets, which are scene-linear).
* A pattern factor ``f`` in [0, 1] (defined per preset below) mixes
  ``color_a`` → ``color_b`` (Mix node, factor ``f``) into ``Base Color`` and
  ``roughness`` → ``roughness_b`` (Map Range) into ``Roughness``.
* ``Metallic`` = ``metallic``; ``Specular IOR Level`` = ``specular``.
* Bump: Bump node, ``Height`` = ``f`` (or the height given per preset),
  ``Strength`` = ``bump_strength``, ``Distance`` = ``bump_distance`` (metres) → Normal.
* ``detail`` and ``distortion`` go to the Noise/Wave textures' sockets of the same name.

Common keys (all presets): ``color_a`` [3], ``color_b`` [3], ``scale``, ``offset`` [3],
``roughness``, ``roughness_b``, ``metallic``, ``specular``, ``bump_strength``,
``bump_distance``, ``detail``, ``distortion``.

Pattern factor per preset (the node recipe)
-------------------------------------------
``wood``
    Coordinates scaled by (1, 1, ``grain_stretch``) along the object's z (the grain
    runs along x). ``f`` = Wave Texture (``RINGS``, rings direction ``Z``, Scale =
    ``ring_scale`` / ``scale``, Distortion = ``distortion``, Detail = ``detail``),
    through a Color Ramp (linear) from 0.2 to 0.8.
``metal``
    ``f`` = Noise Texture (Detail = ``detail``) of the coordinates scaled by
    (1, ``brush_stretch``, ``brush_stretch``) — streaks along x (brushed look); Principled
    ``Anisotropic`` = ``anisotropic``. ``metallic`` is ≥ 0.9.
``fabric``
    Two Wave Textures (``BANDS``, directions ``X`` and ``Y``, Scale =
    ``weave_scale`` / ``scale``, profile ``SINE``); ``f`` = their product multiplied by
    ``thread_contrast``; Principled ``Sheen Weight`` = ``sheen``.
``tiles``
    Brick Texture, Scale = 1 on the raw Object coordinates (metres, ``scale`` unused for
    the bricks): ``Brick Width`` = ``tile_size`` × ``tile_aspect``, ``Row Height`` =
    ``tile_size``, ``Mortar Size`` = ``grout_width``, ``Offset`` = ``row_offset``
    (frequency 2), ``Color1`` = ``color_a``, ``Color2`` = ``color_a`` × (1 −
    ``color_variation``), ``Mortar`` = ``color_b``. ``f`` = the Brick ``Fac`` output
    (1 in the grout), so grout gets ``roughness_b`` and the bump sinks the grout.
``concrete``
    ``f`` = Noise Texture (Detail = ``detail``, Distortion = ``distortion``) mixed
    (``MULTIPLY``, factor ``pore_density``) with a Voronoi Texture ``F1`` distance of
    Scale = ``pore_scale`` / ``scale``, thresholded with a Color Ramp at 0.05 (pores).
``marble``
    ``f`` = Wave Texture (``BANDS``, Scale = 1, Distortion = ``distortion``, Detail =
    ``detail``) through a Color Ramp whose two stops are 0.5 ± 0.5 / ``vein_sharpness``
    (sharper veins for larger values); ``color_b`` is the vein colour.
``plastic``
    ``f`` = Noise Texture (Detail = ``detail``) thresholded by a Color Ramp at
    1 − ``speckle`` (sparse speckles of ``color_b``); mostly smooth and uniform.
``paper``
    ``f`` = Noise Texture (Detail = ``detail``, Scale = ``fiber_scale`` / ``scale``)
    — faint fibres; bump tiny.

The values below are the sampling ranges (uniform); colours are drawn in HSV
(hue in turns, saturation, value) and converted to linear RGB.
"""
from __future__ import annotations

import colorsys
from typing import Any, TypedDict

import numpy as np

from ..core.errors import InputError
from ..scene.scene_spec import MaterialSpec

#: A sampling range ``(lo, hi)``; a colour's ranges of hue (turns), saturation, value.
Range = tuple[float, float]
HsvRanges = tuple[Range, Range, Range]


class PresetRanges(TypedDict):
    """One preset's sampling ranges: ``colors`` key → HSV ranges, ``ranges`` key → range."""

    colors: dict[str, HsvRanges]
    ranges: dict[str, Range]


#: Keys every preset has, with their sampling ranges when the preset doesn't override.
_COMMON: dict[str, Range] = {
    "scale": (2.0, 8.0),
    "roughness": (0.3, 0.8),
    "roughness_b": (0.4, 0.9),
    "metallic": (0.0, 0.0),
    "specular": (0.3, 0.6),
    "bump_strength": (0.05, 0.3),
    "bump_distance": (0.0005, 0.002),
    "detail": (2.0, 6.0),
    "distortion": (0.0, 2.0),
}

#: preset → {"colors": {key: ((h0, h1), (s0, s1), (v0, v1))}, "ranges": {key: (lo, hi)}}.
#: ``ranges`` holds the preset-specific keys and overrides of :data:`_COMMON`.
_PRESETS: dict[str, PresetRanges] = {
    "wood": {
        "colors": {"color_a": ((0.05, 0.10), (0.45, 0.75), (0.45, 0.80)),
                   "color_b": ((0.04, 0.09), (0.55, 0.85), (0.15, 0.40))},
        "ranges": {"ring_scale": (20.0, 60.0), "grain_stretch": (0.05, 0.3), "distortion": (2.0, 8.0),
                   "roughness": (0.4, 0.7), "roughness_b": (0.5, 0.8)},
    },
    "metal": {
        "colors": {"color_a": ((0.0, 1.0), (0.0, 0.15), (0.55, 0.95)),
                   "color_b": ((0.0, 1.0), (0.0, 0.15), (0.35, 0.75))},
        "ranges": {"metallic": (0.9, 1.0), "roughness": (0.15, 0.45), "roughness_b": (0.25, 0.6),
                   "brush_stretch": (20.0, 80.0), "anisotropic": (0.0, 0.8), "bump_strength": (0.0, 0.1)},
    },
    "fabric": {
        "colors": {"color_a": ((0.0, 1.0), (0.2, 0.8), (0.2, 0.8)),
                   "color_b": ((0.0, 1.0), (0.1, 0.6), (0.1, 0.5))},
        "ranges": {"weave_scale": (150.0, 500.0), "thread_contrast": (0.3, 1.0), "sheen": (0.2, 0.8),
                   "roughness": (0.75, 0.95), "roughness_b": (0.8, 1.0)},
    },
    "tiles": {
        "colors": {"color_a": ((0.0, 1.0), (0.0, 0.5), (0.5, 0.95)),
                   "color_b": ((0.05, 0.12), (0.0, 0.2), (0.3, 0.7))},
        "ranges": {"tile_size": (0.05, 0.3), "tile_aspect": (1.0, 2.0), "grout_width": (0.002, 0.008),
                   "row_offset": (0.0, 0.5), "color_variation": (0.0, 0.2),
                   "roughness": (0.05, 0.35), "roughness_b": (0.8, 1.0), "bump_strength": (0.2, 0.6)},
    },
    "concrete": {
        "colors": {"color_a": ((0.05, 0.15), (0.0, 0.12), (0.35, 0.7)),
                   "color_b": ((0.05, 0.15), (0.0, 0.12), (0.15, 0.4))},
        "ranges": {"pore_scale": (80.0, 300.0), "pore_density": (0.2, 0.8),
                   "roughness": (0.7, 0.95), "roughness_b": (0.8, 1.0), "bump_strength": (0.1, 0.4)},
    },
    "marble": {
        "colors": {"color_a": ((0.0, 1.0), (0.0, 0.1), (0.75, 0.98)),
                   "color_b": ((0.0, 1.0), (0.0, 0.3), (0.05, 0.5))},
        "ranges": {"vein_sharpness": (1.5, 6.0), "distortion": (4.0, 12.0), "scale": (1.0, 4.0),
                   "roughness": (0.05, 0.3), "roughness_b": (0.1, 0.4), "bump_strength": (0.0, 0.05)},
    },
    "plastic": {
        "colors": {"color_a": ((0.0, 1.0), (0.3, 0.9), (0.3, 0.9)),
                   "color_b": ((0.0, 1.0), (0.0, 0.5), (0.1, 0.9))},
        "ranges": {"speckle": (0.0, 0.15), "scale": (50.0, 200.0),
                   "roughness": (0.2, 0.6), "roughness_b": (0.2, 0.6), "bump_strength": (0.0, 0.05)},
    },
    "paper": {
        "colors": {"color_a": ((0.08, 0.16), (0.0, 0.15), (0.75, 0.95)),
                   "color_b": ((0.08, 0.16), (0.0, 0.2), (0.6, 0.85))},
        "ranges": {"fiber_scale": (200.0, 600.0),
                   "roughness": (0.8, 0.95), "roughness_b": (0.85, 1.0), "bump_strength": (0.0, 0.05)},
    },
}

PRESET_NAMES = tuple(_PRESETS)
VECTOR_KEYS = ("color_a", "color_b", "offset")

#: preset → sorted tuple of its ``params`` keys (the executor's contract).
SCHEMA = {
    name: tuple(sorted(set(_COMMON) | set(p["ranges"]) | set(p["colors"]) | {"offset"}))
    for name, p in _PRESETS.items()
}


def param_range(preset: str, key: str) -> Range:
    """Sampling range ``(lo, hi)`` of a scalar key of a preset (``KeyError`` for a key
    that is not one: every scalar of :data:`SCHEMA` has one)."""
    ranges = _PRESETS[preset]["ranges"]
    return ranges[key] if key in ranges else _COMMON[key]


def hsv_to_linear_rgb(h: float, s: float, v: float) -> list:
    """HSV (hue in turns, all in [0, 1]) → linear RGB ``[3]`` (sRGB transfer removed)."""
    srgb = colorsys.hsv_to_rgb(h % 1.0, s, v)
    return [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in srgb]  # scalar math: bit-stable


def sample_params(preset: str, rng: np.random.Generator) -> dict[str, Any]:
    """Draw the ``params`` of ``preset``: every key of ``SCHEMA[preset]``.

    Keys are drawn in sorted order, so the same generator state gives the same dict.
    """
    if preset not in _PRESETS:
        raise InputError(f"unknown material preset {preset!r} (known: {', '.join(PRESET_NAMES)})")
    p = _PRESETS[preset]
    params: dict[str, Any] = {}
    for key in SCHEMA[preset]:
        if key in p["colors"]:
            (h0, h1), (s0, s1), (v0, v1) = p["colors"][key]
            params[key] = hsv_to_linear_rgb(rng.uniform(h0, h1), rng.uniform(s0, s1), rng.uniform(v0, v1))
        elif key == "offset":
            params[key] = [float(v) for v in rng.uniform(-10.0, 10.0, size=3)]
        else:
            lo, hi = param_range(preset, key)
            params[key] = float(rng.uniform(lo, hi))
    return params


def sample_material(rng: np.random.Generator, presets: list | None = None) -> MaterialSpec:
    """A random procedural material: preset uniformly from ``presets`` (default all)."""
    names = list(presets or PRESET_NAMES)
    preset = names[int(rng.integers(len(names)))]
    return MaterialSpec(kind="procedural", preset=preset, params=sample_params(preset, rng))


def check_params(preset: str, params: dict) -> None:
    """Raise :class:`InputError` unless ``params`` has exactly the keys of the preset,
    colours/offsets of length 3 and scalars finite."""
    if preset not in SCHEMA:
        raise InputError(f"unknown material preset {preset!r} (known: {', '.join(PRESET_NAMES)})")
    want, have = set(SCHEMA[preset]), set(params)
    if want != have:
        raise InputError(
            f"material preset {preset!r}: missing {sorted(want - have)}, unexpected {sorted(have - want)}")
    for key, value in params.items():
        arr = np.asarray(value, dtype=np.float64)
        shape = (3,) if key in VECTOR_KEYS else ()
        if arr.shape != shape or not np.all(np.isfinite(arr)):
            raise InputError(f"material preset {preset!r}: {key} must be a finite {shape or 'scalar'} value")


def _luminance(rgb) -> float:
    r, g, b = (float(v) for v in rgb)
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def fit_to_object(material: MaterialSpec, size_m: float, min_contrast: float = 0.35) -> MaterialSpec:
    """A copy of a procedural material made to read as a texture on an object of about
    ``size_m`` metres (its largest extent), not as a flat colour.

    The presets' ranges suit a support a metre or more across; on a 0.1 m object their
    noise and veins would be wider than the object. Here ``scale`` (features per metre)
    becomes 2–6 features per object and ``tile_size`` 15–40 % of it, keeping the drawn
    value's place in its range (no new draws: the spec stays a function of the seed);
    and the two colours differ in linear luminance by at least ``min_contrast`` of the
    brighter (the darker one is darkened). Other kinds are returned unchanged.
    """
    if material.kind != "procedural" or not material.preset or size_m <= 0:
        return material
    params: dict[str, Any] = {k: (list(v) if isinstance(v, list) else v) for k, v in material.params.items()}
    preset = material.preset

    def place(key: str) -> float:
        lo, hi = param_range(preset, key)
        return float(np.clip((params[key] - lo) / (hi - lo), 0.0, 1.0)) if hi > lo else 0.5

    if "scale" in params and preset != "tiles":
        params["scale"] = (2.0 + 4.0 * place("scale")) / float(size_m)
    if "tile_size" in params:
        params["tile_size"] = float(size_m) * (0.15 + 0.25 * place("tile_size"))
    la, lb = _luminance(params["color_a"]), _luminance(params["color_b"])
    bright = max(la, lb)
    if bright > 1e-6 and abs(la - lb) < min_contrast * bright:
        key, dark = ("color_b", lb) if lb <= la else ("color_a", la)
        factor = bright * (1.0 - min_contrast) / max(dark, 1e-6)
        params[key] = [float(v) * factor for v in params[key]]
    check_params(preset, params)
    return MaterialSpec(kind="procedural", preset=preset, params=params)
