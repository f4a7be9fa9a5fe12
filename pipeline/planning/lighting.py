"""Random lights (area / point / sun) whose intensities provably keep the object exposed.

Units are Blender's, which are radiometric (measured with the bpy 5.0.1 wheel, Cycles,
white Diffuse BSDF, Standard view transform — pixel value = albedo × E / π):

* sun of strength ``S`` → irradiance ``E = S`` W/m² (perpendicular);
* point light of power ``P`` W at distance ``d`` → ``E = P / (4 π d²)``;
* area light (square, Lambertian) of power ``P`` at distance ``d`` on its axis →
  ``E ≈ P / (π d²)`` (the small-light limit, an upper bound for a finite square);
* world background of strength ``s`` and colour ``c`` → pixel ``albedo × s × c``.

Exposure is expressed as the linear pixel value of a *white* diffuse surface,
``v = E / π`` (1.0 = white clips with the Standard transform). The planner draws a key
light with value ``key_value`` at the object centre, fill lights as a share of it and
a world ambient, then rescales so that :func:`exposure_bounds`' upper bound — every
light at the nearest point of the object's bounding sphere, perpendicular, plus the
ambient, in the brightest colour channel — stays ≤ ``max_value``; the key alone keeps
the centre bright (only a key too bright on its own is dimmed). The key is placed on the camera's side of the object
(azimuth within ``key_azimuth_deg`` of the camera) so the visible side is lit.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.frames import OPENCV_TO_BLENDER_CAMERA, look_at_opencv
from ..scene.scene_spec import LightSpec
from .recipe_schema import LightSettings

#: sRGB (D65) primaries: XYZ → linear RGB.
_XYZ_TO_LINEAR_SRGB = np.array(
    [[3.2404542, -1.5371385, -0.4985314],
     [-0.9692660, 1.8760108, 0.0415560],
     [0.0556434, -0.2040259, 1.0572252]]
)

def planckian_xy(kelvin: float) -> tuple:
    """CIE 1931 chromaticity ``(x, y)`` of a black body at ``kelvin`` (1667–25000 K),
    Kim et al.'s cubic-spline fit of the Planckian locus."""
    T = float(np.clip(kelvin, 1667.0, 25000.0))
    if T <= 4000.0:
        x = -0.2661239e9 / T**3 - 0.2343589e6 / T**2 + 0.8776956e3 / T + 0.179910
    else:
        x = -3.0258469e9 / T**3 + 2.1070379e6 / T**2 + 0.2226347e3 / T + 0.240390
    if T <= 2222.0:
        y = -1.1063814 * x**3 - 1.34811020 * x**2 + 2.18555832 * x - 0.20219683
    elif T <= 4000.0:
        y = -0.9549476 * x**3 - 1.37418593 * x**2 + 2.09137015 * x - 0.16748867
    else:
        y = 3.0817580 * x**3 - 5.87338670 * x**2 + 3.75112997 * x - 0.37001483
    return x, y


def color_temperature_to_linear_rgb(kelvin: float) -> np.ndarray:
    """Linear sRGB ``(3,)`` of a black body, scaled so the largest channel is 1."""
    x, y = planckian_xy(kelvin)
    XYZ = np.array([x / y, 1.0, (1.0 - x - y) / y])
    rgb = np.clip(_XYZ_TO_LINEAR_SRGB @ XYZ, 0.0, None)
    return rgb / rgb.max()


def irradiance_at(light: LightSpec, points: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
    """Irradiance ``(n,)`` W/m² of one light at world ``points (n, 3)``, unshadowed.

    With ``normals (n, 3)`` the cosine at the surface is applied (back faces get 0);
    without, surfaces are taken as facing the light. Area lights also apply their own
    Lambertian emission cosine.
    """
    T = np.asarray(light.T_world_light, dtype=np.float64)
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    forward = -T[:3, 2]  # lights shine along local -z
    if light.kind == "sun":
        to_light = np.broadcast_to(-forward, points.shape)
        E = np.full(len(points), float(light.power))
    else:
        v = T[:3, 3] - points
        d = np.linalg.norm(v, axis=1)
        to_light = v / d[:, None]
        if light.kind == "area":
            emit_cos = np.clip(-(to_light @ forward), 0.0, None)
            E = light.power * emit_cos / (np.pi * d * d)
        else:  # point / spot (spots are planned as points inside their cone)
            E = light.power / (4.0 * np.pi * d * d)
    if normals is not None:
        E = E * np.clip(np.einsum("ij,ij->i", np.asarray(normals, dtype=np.float64), to_light), 0.0, None)
    return E


@dataclass(frozen=True)
class ExposureBounds:
    """Analytic white-diffuse pixel values (linear, 1 = white) of :func:`exposure_bounds`.

    ``upper``: every light at the sphere point nearest to it (or the full sun),
    perpendicular, plus the ambient — no surface point can be brighter. ``key_center``:
    the first light at the centre (facing it). ``ambient``: the world's contribution.
    """

    upper: float
    key_center: float
    ambient: float


def exposure_bounds(lights: Sequence[LightSpec], world: dict | None, center, radius: float) -> ExposureBounds:
    """Analytic white-diffuse pixel values on an object inside the sphere (``center (3,)``,
    ``radius`` m), without shadows, in the brightest colour channel
    (:class:`ExposureBounds`). ``world``: a spec's world (``strength``, ``color``);
    ``None``: no ambient."""
    center = np.asarray(center, dtype=np.float64)
    upper = 0.0
    for light in lights:
        cmax = float(np.max(light.color))
        if light.kind == "sun":
            upper += light.power * cmax / np.pi
            continue
        pos = np.asarray(light.T_world_light, dtype=np.float64)[:3, 3]
        d = np.linalg.norm(pos - center)
        near = center + (pos - center) / d * min(radius, 0.999 * d)
        # Perpendicular incidence and (for area lights) on-axis emission: the maximum.
        if light.kind == "area":
            E = light.power / (np.pi * np.sum((pos - near) ** 2))
        else:
            E = light.power / (4.0 * np.pi * np.sum((pos - near) ** 2))
        upper += E * cmax / np.pi
    ambient = 0.0 if world is None else float(world["strength"]) * float(np.max(world["color"]))
    key = lights[0] if lights else None
    key_center = 0.0
    if key is not None:
        key_center = float(irradiance_at(key, center[None])[0]) * float(np.max(key.color)) / np.pi
    return ExposureBounds(float(upper + ambient), key_center, ambient)


def _power_for_value(kind: str, value: float, distance: float) -> float:
    """Power (W, or W/m² for sun) that gives white-diffuse ``value`` at ``distance``."""
    E = np.pi * value
    if kind == "sun":
        return E
    if kind == "area":
        return E * np.pi * distance**2
    return E * 4.0 * np.pi * distance**2


def _light_transform(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``T_world_light`` of a light at ``position`` shining at ``target`` (local -z)."""
    return look_at_opencv(position, target) @ OPENCV_TO_BLENDER_CAMERA


def _direction(azimuth: float, elevation: float) -> np.ndarray:
    """Unit vector (world, y up) for azimuth from +x towards +z and elevation, radians."""
    return np.array([np.cos(elevation) * np.cos(azimuth), np.sin(elevation), np.cos(elevation) * np.sin(azimuth)])


def plan_lights(center, radius: float, camera_position, rng: np.random.Generator, settings: LightSettings):
    """Random lights around an object and a world background.

    ``center (3,)``: object centre (world, m); ``radius``: its bounding radius (m);
    ``camera_position (3,)``; ``settings``: the recipe's ``lights``. Returns ``(lights, world)``: a list of
    :class:`LightSpec` (key light first) and the spec's ``world`` dict. The exposure
    guarantee of the module docstring holds for any draw (see :func:`exposure_bounds`).
    """
    p = settings
    center = np.asarray(center, dtype=np.float64)
    cam = np.asarray(camera_position, dtype=np.float64) - center
    cam_az = np.arctan2(cam[2], cam[0])
    kinds, weights = list(p.kinds), np.asarray(p.kind_weights, dtype=np.float64)
    weights = weights / weights.sum()

    def one(kind, azimuth, elevation, value):
        dist = radius * rng.uniform(*p.distance_radii)
        direction = _direction(azimuth, elevation)
        pos = center + direction * dist
        temp = float(rng.uniform(*p.temperature_K))
        if kind == "sun":
            size = float(rng.uniform(0.01, 0.1))  # angular diameter, rad
        elif kind == "area":
            size = float(rng.uniform(0.3, 1.0) * radius * 2.0)
        else:
            size = float(rng.uniform(0.05, 0.2) * radius)
        return LightSpec(
            kind=kind,
            T_world_light=_light_transform(pos, center).tolist(),
            power=float(_power_for_value(kind, value, dist)),
            color=[float(c) for c in color_temperature_to_linear_rgb(temp)],
            size=size,
            temperature_K=temp,
        )

    max_az = np.radians(p.key_azimuth_deg)
    key_kind = kinds[int(rng.choice(len(kinds), p=weights))]
    key_value = float(rng.uniform(*p.key_value))
    lights = [one(key_kind, cam_az + rng.uniform(-max_az, max_az),
                  np.radians(rng.uniform(*p.key_elevation_deg)), key_value)]
    n_fill = int(rng.integers(p.n_fill[0], p.n_fill[1] + 1))
    for _ in range(n_fill):
        kind = kinds[int(rng.choice(len(kinds), p=weights))]
        lights.append(one(kind, rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(10.0, 80.0)),
                          key_value * float(rng.uniform(*p.fill_share))))
    world_temp = float(rng.uniform(*p.temperature_K))
    world: dict[str, Any] = {"color": [float(c) for c in color_temperature_to_linear_rgb(world_temp)],
             "strength": float(rng.uniform(*p.world_value)), "temperature_K": world_temp}
    # Fit the upper bound under max_value: shrink the fills (and the ambient) first so the
    # key keeps its drawn value; only a key too bright on its own is scaled itself.
    base = exposure_bounds(lights[:1], world, center, radius).upper
    if base > p.max_value:
        k = p.max_value / base
        lights[0].power *= k
        world["strength"] *= k
        base = p.max_value
    fills = exposure_bounds(lights[1:], None, center, radius).upper
    if fills > 0 and base + fills > p.max_value:
        k = (p.max_value - base) / fills
        for light in lights[1:]:
            light.power *= k
    return lights, world
