"""The two recipes as typed, frozen dataclasses: :class:`BenchmarkRecipe`
(``scene_templates/benchmark.yaml``) and :class:`DRRecipe` (``scene_templates/dr.yaml``).

One place declares every recipe key: its type, its unit (in the field's comment) and
what values it accepts. The values themselves live once, in the shipped YAML files:
these classes have **no defaults**. A recipe of one's own, a recorded one
(``dataset.json["parameters"]``) and the run's overrides change keys of the shipped
file (:func:`.recipe.resolve_template`), so every recipe read here is complete.

:func:`parse_recipe` turns a resolved template mapping into its dataclass. An unknown
key, a missing one or a bad value is one :class:`~pipeline.core.errors.InputError` naming
the file and the dotted key, e.g. ``.../dr.yaml: distractors.n: expected an integer
>= 0, got 'ten'`` (a key an override set reads ``distractors.n (override): ...``).
The planners read the dataclasses; the template mapping itself is what a plan records
(``plan.template``, ``dataset.json["parameters"]``), byte for byte as resolved.
"""
from __future__ import annotations

import math
import types
import typing
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, TypeVar

from ..core.errors import InputError
from ..core.resources import data_file
from ..scene.scene_spec import KNOWN_PASSES
from ..sensors import DEPTH_MODELS
from .materials import PRESET_NAMES

BENCHMARK_PROTOCOL = "objaversepose-benchmark"
DR_PROTOCOL = "onepose-dr"
#: The shipped template of each protocol: the one source of its recipe values.
SHIPPED_TEMPLATES = {BENCHMARK_PROTOCOL: data_file("scene_templates/benchmark.yaml"),
                     DR_PROTOCOL: data_file("scene_templates/dr.yaml")}
#: BOP's largest scene: a recipe starts another scene id past this many images.
MAX_IMAGES_PER_SCENE = 1000
#: Catalog splits ``records.split`` may name: the held-out ``test`` records (the
#: benchmark is open-set), the ``train`` records, or ``all``.
RECORD_SPLITS = ("test", "train", "all")
#: Occluder shapes of the benchmark: another ``catalog`` object or a primitive block.
OCCLUDER_SHAPES = ("box", "cylinder", "catalog")
#: Primitive distractor shapes of DR sets.
DISTRACTOR_SHAPES = ("box", "cylinder", "sphere")
LIGHT_KINDS = ("area", "point", "sun")
PLACEMENT_MODES = ("physics", "separated")


# --- what a key accepts ------------------------------------------------------------------
@dataclass(frozen=True)
class Check:
    """A condition on a value: ``holds(value)``; ``phrase`` says it in an error
    (``">= 0"``; a callable: names listed lazily, to keep imports light). ``alone``: the
    phrase describes the value without its type (``one of a, b``)."""

    phrase: str | Callable[[], str]
    holds: Callable[[Any], bool]
    alone: bool = False

    def text(self) -> str:
        return self.phrase if isinstance(self.phrase, str) else self.phrase()


def at_least(lo: float) -> Check:
    return Check(f">= {lo:g}", lambda v: v >= lo)


def above(lo: float) -> Check:
    return Check(f"> {lo:g}", lambda v: v > lo)


def within(lo: float, hi: float) -> Check:
    return Check(f"in [{lo:g}, {hi:g}]", lambda v: lo <= v <= hi)


def inside(lo: float, hi: float) -> Check:
    """The open interval ``(lo, hi)``."""
    return Check(f"in ({lo:g}, {hi:g})", lambda v: lo < v < hi)


def one_of(names: Sequence[Any] | Callable[[], Sequence[Any]]) -> Check:
    listed = names if callable(names) else (lambda: names)
    return Check(lambda: "one of " + ", ".join(map(str, listed())), lambda v: v in listed(), alone=True)


#: A share: in (0, 1].
FRACTION = Check("in (0, 1]", lambda v: 0.0 < v <= 1.0)
#: A ``[lo, hi]`` pair in order.
ORDERED = Check("with lo <= hi", lambda v: v[0] <= v[1])
NON_EMPTY = Check("not empty", lambda v: len(v) > 0)


def key(*checks: Check, each: Sequence[Check] = ()) -> Any:
    """A recipe key (no default: the shipped YAML holds the value). ``checks`` hold for
    the value; ``each`` for every element of a list or pair."""
    return field(metadata={"checks": tuple(checks), "each": tuple(each)})


# --- shared sections ---------------------------------------------------------------------
@dataclass(frozen=True)
class CameraSettings:
    """``camera``: one pinhole camera, pixel centres at integer coordinates."""

    #: ``(width, height)`` px.
    resolution: tuple[int, int] = key(each=[above(0)])
    #: Horizontal field of view, degrees; ``fx = fy = (w / 2) / tan(hfov / 2)``.
    hfov_deg: float = key(inside(0.0, 180.0))
    #: Explicit focal lengths, px (win over ``hfov_deg``; ``fy`` null: ``fx``).
    fx: float | None = key(above(0.0))
    fy: float | None = key(above(0.0))
    #: Principal point, px (null: the image centre, ``(w - 1) / 2``).
    cx: float | None = key()
    cy: float | None = key()
    #: Clipping distances, m.
    clip_start: float = key(above(0.0))
    clip_end: float = key(above(0.0))

    def cross_checks(self) -> Iterator[tuple[str, str]]:
        if self.clip_end <= self.clip_start:
            yield "clip_end", f"must exceed clip_start {self.clip_start:g} m, got {self.clip_end:g}"


@dataclass(frozen=True)
class RenderSettings:
    """``render``: Cycles settings of every frame."""

    engine: str = key(NON_EMPTY)
    #: Samples per pixel.
    samples: int = key(at_least(1))
    #: ``OIDN`` or null (none).
    denoiser: str | None = key(NON_EMPTY)
    max_bounces: int = key(at_least(0))
    #: Film exposure, stops.
    exposure: float = key()
    #: ``cpu`` | ``auto`` | a GPU backend (checked when the render job picks a device).
    device: str = key(NON_EMPTY)


@dataclass(frozen=True)
class OutputSettings:
    """``output``: what the dataset writer writes."""

    #: Sensor depth model of ``depth/`` (:data:`pipeline.sensors.DEPTH_MODELS`).
    depth_model: str = key(one_of(DEPTH_MODELS.names))
    #: Sensor profile YAML of the non-ideal models (null: ``configs/sensors/d415.yaml``).
    depth_profile: str | None = key(NON_EMPTY)
    #: BOP ``depth_scale``: mm per uint16 depth unit.
    depth_scale_mm: float = key(above(0.0))
    rgb_format: str = key(one_of(("png",)))


@dataclass(frozen=True)
class LightSettings:
    """``lights``: random area / point / sun lights per view (:mod:`.lighting`: units
    and the exposure bound). Values are *white-diffuse linear pixel values* (1 = white
    clips)."""

    kinds: tuple[str, ...] = key(NON_EMPTY, each=[one_of(LIGHT_KINDS)])
    #: Relative draw weight of each of ``kinds``.
    kind_weights: tuple[float, ...] = key(each=[at_least(0.0)])
    #: Extra lights besides the key, inclusive range.
    n_fill: tuple[int, int] = key(ORDERED, each=[at_least(0)])
    #: Colour temperature range, K.
    temperature_K: tuple[float, float] = key(ORDERED, each=[above(0.0)])
    #: Value of the key light at the object's centre.
    key_value: tuple[float, float] = key(ORDERED, each=[above(0.0)])
    #: Each fill light's value as a share of the key's.
    fill_share: tuple[float, float] = key(ORDERED, each=[at_least(0.0)])
    #: Ambient value of the world background.
    world_value: tuple[float, float] = key(ORDERED, each=[at_least(0.0)])
    #: Light distance from the object's centre, in its bounding radii.
    distance_radii: tuple[float, float] = key(ORDERED, each=[above(1.0)])
    #: The key light stays within this azimuth of the camera, degrees.
    key_azimuth_deg: float = key(within(0.0, 180.0))
    #: Elevation range of the key light, degrees.
    key_elevation_deg: tuple[float, float] = key(ORDERED, each=[within(-90.0, 90.0)])
    #: Upper bound of any white-diffuse point's value (rescaled below it: never clips).
    max_value: float = key(above(0.0))

    def cross_checks(self) -> Iterator[tuple[str, str]]:
        if len(self.kind_weights) != len(self.kinds):
            yield "kind_weights", f"expected one weight per kind ({len(self.kinds)}), got {len(self.kind_weights)}"
        elif sum(self.kind_weights) <= 0.0:
            yield "kind_weights", "must not all be 0"


@dataclass(frozen=True)
class Recipe:
    """What both recipes hold: ``protocol``, ``template_version``, ``seed`` (of every
    random draw), ``split`` (the BOP split folder), ``camera``, ``lights``, ``render``,
    ``passes`` (raw passes rendered per frame) and ``output``."""

    protocol: str
    template_version: int = key(one_of((1,)))
    seed: int = key()
    split: str = key(NON_EMPTY)
    camera: CameraSettings = key()
    lights: LightSettings = key()
    render: RenderSettings = key()
    passes: tuple[str, ...] = key(NON_EMPTY, each=[one_of(KNOWN_PASSES)])
    output: OutputSettings = key()

    @property
    def visibility_tolerance(self) -> float | None:
        """``|measured - target|`` allowed of a frame's visibility (``None``: the recipe
        plans no visibility levels)."""
        return None


# --- the benchmark ------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordSettings:
    """``records``: which catalog records are rendered as targets."""

    #: One of :data:`RECORD_SPLITS`.
    split: str = key(one_of(RECORD_SPLITS))
    #: Refuse models whose frame or symmetry provenance is still ``auto``.
    require_reviewed: bool = key()


@dataclass(frozen=True)
class BenchmarkViews:
    """``views``: the camera ring of each object (:func:`.cameras.benchmark_views`)."""

    #: Candidate directions, uniform by area over the upper hemisphere.
    n_candidates: int = key(at_least(1))
    #: Views kept by farthest-point selection.
    n_views: int = key(at_least(1))
    #: Elevation range of kept views, degrees.
    elevation_band: tuple[float, float] = key(ORDERED, each=[within(0.0, 90.0)])
    #: Share of the shorter image side the object's bounding sphere spans (sets the
    #: camera distance); dimensionless.
    fill: float = key(FRACTION)
    #: Cameras never come nearer, m (a depth sensor's minimum range).
    min_distance_m: float = key(at_least(0.0))


@dataclass(frozen=True)
class VisibilitySettings:
    """``visibility``: the occlusion levels of each view."""

    #: Visible fraction per rendering of a view (BOP's definition), each in (0, 1].
    levels: tuple[float, ...] = key(NON_EMPTY, each=[FRACTION])
    #: ``|measured - target|`` visible fraction allowed; beyond it a frame is flagged.
    tolerance: float = key(at_least(0.0))
    #: Occluder placements tried per frame.
    max_attempts: int = key(at_least(1))


@dataclass(frozen=True)
class OccluderSettings:
    """``occluders``: one per occluded frame (:mod:`.occlusion`). Sizes are relative to
    the target: its bounding diameter, radius or height, as each key says."""

    #: Of :data:`OCCLUDER_SHAPES`.
    shapes: tuple[str, ...] = key(NON_EMPTY, each=[one_of(OCCLUDER_SHAPES)])
    #: Relative draw weight of each of ``shapes``.
    shape_weights: tuple[float, ...] = key(each=[at_least(0.0)])
    #: Occluder size, in target bounding diameters (a catalog object keeps its natural
    #: size inside this band).
    size_factor: tuple[float, float] = key(ORDERED, each=[above(0.0)])
    #: Bounding-diameter cap, in target bounding diameters (only the last resort exceeds it).
    max_size_factor: float = key(above(0.0))
    #: A primitive's depth / width (dimensionless): blocks and cans, not slabs.
    aspect: tuple[float, float] = key(ORDERED, each=[above(0.0)])
    #: A standing primitive's height, in target heights.
    height_factor: tuple[float, float] = key(ORDERED, each=[above(0.0)])
    #: Size factor after a placement that hid too little (dimensionless, >= 1).
    growth: float = key(at_least(1.0))
    #: Clearance to the target's bounding sphere, in target bounding radii.
    gap_factor: float = key(at_least(0.0))
    #: Share of the (horizontal) camera distance an occluder stays short of the camera
    #: (standing: of its foot point); dimensionless.
    camera_clearance: float = key(within(0.0, 1.0))
    #: Other catalog objects available as occluders per target.
    catalog_pool: int = key(at_least(0))
    #: Procedural material presets of primitive occluders (:mod:`.materials`).
    materials: tuple[str, ...] = key(NON_EMPTY, each=[one_of(PRESET_NAMES)])

    def cross_checks(self) -> Iterator[tuple[str, str]]:
        if len(self.shape_weights) != len(self.shapes):
            yield "shape_weights", f"expected one weight per shape ({len(self.shapes)}), got {len(self.shape_weights)}"


@dataclass(frozen=True)
class BenchmarkSupport:
    """``support``: the square slab the object stands on (top at y = 0)."""

    #: Side, in target bounding radii ...
    extent_radii: float = key(above(0.0))
    #: ... but at least this, m.
    min_extent: float = key(above(0.0))
    #: Slab thickness, m.
    thickness: float = key(above(0.0))
    materials: tuple[str, ...] = key(NON_EMPTY, each=[one_of(PRESET_NAMES)])


@dataclass(frozen=True)
class BenchmarkRecipe(Recipe):
    """The ObjaversePose benchmark recipe (:func:`.benchmark.plan_benchmark`)."""

    protocol: str = key(one_of((BENCHMARK_PROTOCOL,)))
    records: RecordSettings = key()
    views: BenchmarkViews = key()
    visibility: VisibilitySettings = key()
    occluders: OccluderSettings = key()
    support: BenchmarkSupport = key()

    @property
    def visibility_tolerance(self) -> float | None:
        return self.visibility.tolerance


# --- DR fine-tuning sets ------------------------------------------------------------------
def _variant_kinds() -> tuple[str, ...]:
    from ..assets.variants import VARIANT_KINDS  # lazily: texture baking is a heavy import

    return VARIANT_KINDS


@dataclass(frozen=True)
class VariantSettings:
    """``variants``: texture variants of each target (:mod:`pipeline.assets.variants`)."""

    #: Variants per scene besides the original.
    n: int = key(at_least(0))
    #: Generated variants per object (without ``--variants-from``; 0: ``n``).
    pool: int = key(at_least(0))
    #: Kinds cycled over the generated pool (:data:`pipeline.assets.variants.VARIANT_KINDS`).
    kinds: tuple[str, ...] = key(NON_EMPTY, each=[one_of(_variant_kinds)])
    #: Baked texture side, px.
    texture_size: int = key(at_least(1))
    #: Least difference in some sRGB channel (0–1) of a recolouring's mean colour from
    #: every earlier variant's.
    min_difference: float = key(within(0.0, 1.0))
    #: ``--variants-from``: accepted shape error after alignment (symmetric p95 surface
    #: distance / diameter, dimensionless).
    tolerance: float = key(above(0.0))


@dataclass(frozen=True)
class TargetSettings:
    """``targets``: the original and its variants in the middle of the floor."""

    #: Radius of the targets' disc, in units of ``sqrt(n targets)`` × their mean
    #: footprint radius (dimensionless): ``spread * sqrt(n) * r_mean`` m.
    spread: float = key(above(0.0))
    #: Resting poses rarer than this probability (trimesh stable poses) are not used.
    min_pose_probability: float = key(within(0.0, 1.0))


@dataclass(frozen=True)
class DistractorSettings:
    """``distractors``: other objects in each scene."""

    #: Distractors per scene.
    n: int = key(at_least(0))
    #: With ``--distractors-from``: share of BOP models (at their own metric size).
    bop_share: float = key(within(0.0, 1.0))
    #: Share of other catalog objects (the rest: primitives).
    catalog_share: float = key(within(0.0, 1.0))
    #: Other catalog objects drawn from per object.
    catalog_pool: int = key(at_least(0))
    #: Catalog distractors keeping their own texture (else a procedural material).
    asset_material_share: float = key(within(0.0, 1.0))
    #: Of :data:`DISTRACTOR_SHAPES`.
    shapes: tuple[str, ...] = key(NON_EMPTY, each=[one_of(DISTRACTOR_SHAPES)])
    #: Primitive extents, in target bounding diameters.
    size_factor: tuple[float, float] = key(ORDERED, each=[above(0.0)])
    #: Distractor disc radius, in target disc radii (dimensionless; grows when full).
    spread: float = key(above(0.0))
    materials: tuple[str, ...] = key(NON_EMPTY, each=[one_of(PRESET_NAMES)])


@dataclass(frozen=True)
class PhysicsSettings:
    """``placement.physics``: the rigid-body simulation (``blender_addon/physics.py``;
    sent to it as :meth:`to_dict`, in this order)."""

    #: Simulation frames per second.
    fps: int = key(at_least(1))
    substeps: int = key(at_least(1))
    solver_iterations: int = key(at_least(1))
    #: Frames simulated at least ...
    frames: int = key(at_least(1))
    #: ... and at most (until everything is still).
    max_frames: int = key(at_least(1))
    friction: float = key(at_least(0.0))
    restitution: float = key(within(0.0, 1.0))
    linear_damping: float = key(within(0.0, 1.0))
    angular_damping: float = key(within(0.0, 1.0))
    #: Bullet collision margin, m.
    margin_m: float = key(at_least(0.0))

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def cross_checks(self) -> Iterator[tuple[str, str]]:
        if self.max_frames < self.frames:
            yield "max_frames", f"must be at least frames ({self.frames}), got {self.max_frames}"


@dataclass(frozen=True)
class PlacementSettings:
    """``placement``: how a scene's objects come to rest."""

    #: Of :data:`PLACEMENT_MODES`.
    mode: str = key(one_of(PLACEMENT_MODES))
    #: ``separated``: clearance between footprint circles, m.
    gap_m: float = key(at_least(0.0))
    #: ``separated``: positions tried per object before the disc grows by 10 %.
    max_attempts: int = key(at_least(1))
    #: Physics check: an object's lowest point at most this far above the floor or
    #: another object, m.
    rest_tol_m: float = key(above(0.0))
    #: Physics check: deepest interpenetration allowed, m.
    penetration_tol_m: float = key(at_least(0.0))
    #: Physics check: still faster than this at the end = not settled, m/s.
    rest_speed_m_s: float = key(above(0.0))
    #: Physics check: the targets' bounding-sphere radius after settling, in target
    #: bounding diameters, at most this.
    max_target_spread: float = key(above(0.0))
    #: Re-drops of a scene failing the check, then ``separated``.
    retries: int = key(at_least(0))
    physics: PhysicsSettings = key()


@dataclass(frozen=True)
class DRViews:
    """``views``: the cameras of each scene (:func:`.dr.shell_cameras`)."""

    #: Camera poses per scene (one BOP scene per layout).
    n_views: int = key(within(1, MAX_IMAGES_PER_SCENE))
    #: Elevation range, degrees (uniform by area on the shell between them).
    elevation_band: tuple[float, float] = key(ORDERED, each=[inside(0.0, 90.0)])
    #: Share of the shorter image side the targets' bounding sphere spans, drawn per
    #: view (sets the camera distance); dimensionless.
    fill: tuple[float, float] = key(ORDERED, each=[FRACTION])
    #: Cameras never come nearer, m.
    min_distance_m: float = key(at_least(0.0))
    #: Look-at point jitter: the RMS length of the offset from the targets' centre, in
    #: their bounding-sphere radii (dimensionless).
    look_jitter: float = key(at_least(0.0))
    #: Cameras stay this far outside every object's bounding sphere, m.
    object_clearance_m: float = key(at_least(0.0))
    #: Keep views where every target is at least this visible (0: off) ...
    min_target_visib: float = key(within(0.0, 1.0))
    #: ... drawn from this many candidate cameras per kept view ...
    candidates_per_view: int = key(at_least(1))
    #: ... ray-cast at 1 / this resolution.
    visibility_downscale: int = key(at_least(1))


@dataclass(frozen=True)
class DRSupport:
    """``support``: the floor (top at y = 0)."""

    #: Side range, m (drawn per scene; at least the room, else 4 × the farthest camera).
    extent_m: tuple[float, float] = key(ORDERED, each=[above(0.0)])
    #: Floor thickness, m.
    thickness: float = key(above(0.0))
    materials: tuple[str, ...] = key(NON_EMPTY, each=[one_of(PRESET_NAMES)])


@dataclass(frozen=True)
class RoomSettings:
    """``room``: four walls around everything (open top)."""

    #: False: floor and world colour only.
    walls: bool = key()
    #: Inner wall distance from the vertical axis / the horizontal distance of the
    #: farthest camera, light or object point (a ratio, >= 1: walls beyond everything).
    margin: float = key(at_least(1.0))
    #: Wall height / the highest camera's height (a ratio).
    height_factor: float = key(above(0.0))
    #: Wall thickness, m.
    thickness: float = key(above(0.0))
    materials: tuple[str, ...] = key(NON_EMPTY, each=[one_of(PRESET_NAMES)])


@dataclass(frozen=True)
class TextureSettings:
    """``textures``: floors and walls with ``--textures-from`` PBR sets."""

    #: Share of surfaces using a set (the rest: procedural presets).
    share: float = key(within(0.0, 1.0))
    #: Metres one texture repeat covers, range (drawn per surface).
    tile_m: tuple[float, float] = key(ORDERED, each=[above(0.0)])


@dataclass(frozen=True)
class DRRecipe(Recipe):
    """The DR fine-tuning recipe (:func:`.dr.plan_dr`)."""

    protocol: str = key(one_of((DR_PROTOCOL,)))
    #: BOP scenes per novel object.
    scenes_per_object: int = key(at_least(1))
    variants: VariantSettings = key()
    targets: TargetSettings = key()
    distractors: DistractorSettings = key()
    placement: PlacementSettings = key()
    views: DRViews = key()
    support: DRSupport = key()
    room: RoomSettings = key()
    textures: TextureSettings = key()


# --- reading -----------------------------------------------------------------------------
R = TypeVar("R")

#: Recipe class of each ``protocol`` value.
RECIPES: dict[str, type[Recipe]] = {BENCHMARK_PROTOCOL: BenchmarkRecipe, DR_PROTOCOL: DRRecipe}


@dataclass(frozen=True)
class RecipeSource:
    """Where a template mapping came from, for its error messages: ``path`` (the file,
    or ``None``), ``prefix`` (the recipe's key inside that file, e.g. ``parameters`` of a
    ``dataset.json``) and ``overridden`` (dotted keys an override set: their problems
    are the override's, not the file's)."""

    path: str | Path | None = None
    prefix: str = ""
    overridden: Collection[str] = ()

    def error(self, dotted: str, problem: str) -> InputError:
        parts = dotted.split(".")
        by_override = any(".".join(parts[:i]) in self.overridden for i in range(1, len(parts) + 1))
        shown = f"{self.prefix}.{dotted}" if self.prefix else dotted
        if by_override:
            return InputError(f"{shown} (override): {problem}")
        return InputError(f"{shown}: {problem}", self.path)


class _Bad(Exception):
    """A value not of its key's type (``expected``: the type in words)."""

    def __init__(self, expected: str):
        super().__init__(expected)
        self.expected = expected


def _describe(tp: Any) -> str:
    """The type ``tp`` in words: ``an integer``, ``a pair of numbers``, ..."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_describe(a) if a is not type(None) else "null" for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_plural(args[0])}"
        return f"a pair of {_plural(args[0])}" if len(args) == 2 else f"a list of {len(args)} {_plural(args[0])}"
    if is_dataclass(tp):
        return "a mapping"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}[tp]


def _plural(tp: Any) -> str:
    return {int: "integers", float: "numbers", bool: "booleans", str: "strings"}[tp]


def _convert(tp: Any, value: Any) -> Any:
    """``value`` as type ``tp`` (lists become tuples, integers numbers); :class:`_Bad`
    when it is not one."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        try:
            return _convert(inner, value)
        except _Bad:
            raise _Bad(_describe(tp)) from None
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise _Bad(_describe(tp))
        fixed = not (len(args) == 2 and args[1] is Ellipsis)
        if fixed and len(value) != len(args):
            raise _Bad(_describe(tp))
        try:
            return tuple(_convert(args[0], v) for v in value)
        except _Bad:
            raise _Bad(_describe(tp)) from None
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return int(value)
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    raise _Bad(_describe(tp))


def _section(cls: type[R], data: Any, where: str, source: RecipeSource) -> R:
    """The dataclass ``cls`` of the mapping ``data`` found at dotted key ``where``."""
    if not isinstance(data, Mapping):
        raise source.error(where or "template", f"expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    unknown = [k for k in data if k not in known]
    if unknown:
        raise source.error(_join(where, str(unknown[0])), f"unknown key (known: {', '.join(known)})")
    values: dict[str, Any] = {}
    for f in fields(cls):  # type: ignore[arg-type]
        dotted = _join(where, f.name)
        if f.name not in data:
            raise source.error(dotted, "missing key")
        tp, raw = hints[f.name], data[f.name]
        if is_dataclass(tp):
            values[f.name] = _section(tp, raw, dotted, source)  # type: ignore[arg-type]
            continue
        try:
            value = _convert(tp, raw)
        except _Bad as e:
            raise source.error(dotted, f"expected {_expected(e.expected, f)}, got {raw!r}") from None
        if value is not None and not _holds(f, value):
            raise source.error(dotted, f"expected {_expected(_describe(tp), f)}, got {raw!r}")
        values[f.name] = value
    out = cls(**values)
    for name, problem in getattr(out, "cross_checks", lambda: ())():
        raise source.error(_join(where, name), problem)
    return out


def _holds(f: Any, value: Any) -> bool:
    each, checks = f.metadata.get("each", ()), f.metadata.get("checks", ())
    return (all(c.holds(v) for c in each for v in value) and all(c.holds(value) for c in checks))


def _expected(type_words: str, f: Any) -> str:
    """What a key accepts, in words: ``an integer >= 0``, ``one of test, train, all``,
    ``a pair of numbers, each > 0, with lo <= hi``."""
    words, nullable = type_words.removesuffix(" or null"), type_words.endswith(" or null")
    each, checks = f.metadata.get("each", ()), f.metadata.get("checks", ())
    if NON_EMPTY in checks:
        words = words.replace("a ", "a non-empty ", 1)
        checks = tuple(c for c in checks if c is not NON_EMPTY)
    if each:
        words += ", each " + " and ".join(c.text() for c in each)
    for c in checks:
        words = c.text() if c.alone and not each else f"{words}{',' if each else ''} {c.text()}"
    return words + (" or null" if nullable else "")


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def parse_recipe(template: Mapping[str, Any], source: RecipeSource | None = None,
                 kind: type[R] | None = None) -> R:
    """The typed recipe of a resolved ``template`` mapping: its ``protocol``'s class of
    :data:`RECIPES` (or ``kind``, which the protocol must then name). Raises
    :class:`InputError` naming ``source`` and the first unknown, missing or bad key."""
    source = source or RecipeSource()
    if not isinstance(template, Mapping):
        raise source.error(source.prefix or "template", f"expected a mapping, got {template!r}")
    cls = kind or RECIPES.get(str(template.get("protocol")))
    if cls is None:
        raise source.error("protocol", f"expected one of {', '.join(RECIPES)}, got {template.get('protocol')!r}")
    return _section(cls, template, "", source)  # type: ignore[return-value]
