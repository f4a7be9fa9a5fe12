"""What a render run is asked to do, typed: :class:`JobConfig` (how it renders and
writes) and one config per dataset kind (:class:`BenchmarkConfig`, :class:`DRConfig`:
what it changes from its recipe, ``scene_templates/benchmark.yaml`` / ``dr.yaml``).

A field left ``None`` keeps the recipe's value: the YAML holds every default once, and
:meth:`BenchmarkConfig.overrides` / :meth:`DRConfig.overrides` name only the dotted
recipe keys a run sets. The ``poseforge render`` flags are these fields (``--views`` is
``views``, ``--depth-profile`` is ``depth_profile``). Values are checked when a config is
made: a bad one is an :class:`~pipeline.core.errors.InputError` naming the field.
"""
from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..core.errors import InputError
from ..jobs.backends import BackendOptions
from ..jobs.devices import DEVICE_CHOICES
from ..scene.raw_frame import GROUND_TRUTH_METHODS

#: Progress lines of a run (``poseforge render: ...`` on stderr unless quiet).
Log = Callable[[str], None]

DENOISERS = ("oidn", "none")


def _check_count(name: str, value: int | None, minimum: int) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < minimum):
        raise InputError(f"{name} must be a whole number >= {minimum}, not {value!r}")


def _check_choice(name: str, value: str | None, choices: Sequence[str]) -> None:
    if value is not None and value not in choices:
        raise InputError(f"{name} must be one of {', '.join(choices)}, not {value!r}")


@dataclass(frozen=True)
class JobConfig:
    """How a render run renders and writes (the ``poseforge render`` job flags).

    ``workers``: Blender worker processes (``None``: 1 on the CPU, one per GPU on a GPU
    device); ``device``: ``cpu`` | ``auto`` | ``optix`` | ``cuda`` | ``hip`` | ``oneapi`` |
    ``metal`` (``None``: the recipe's ``render.device``, ``auto`` in the shipped recipes:
    the best GPU Cycles reports, else the CPU, said in one line); ``ground_truth``:
    ``raycast`` (default: Embree ray casting of the spec's meshes, in the worker beside
    the RGB render) or ``cycles`` (1-spp Cycles passes on the CPU; depth equal within a
    micrometre, a few silhouette pixels per million differ); ``writers``: processes writing finished scenes while others render (0:
    write after rendering); ``blender``: a Blender binary (``None``: this Python's bpy);
    ``backend``: a name in :data:`pipeline.jobs.backends.BACKENDS` with its
    ``backend_options`` (its :class:`~pipeline.jobs.backends.BackendOptions`, or a mapping
    the backend parses, e.g. ``{"address": "head:6379"}`` for ``ray``); ``raw``: the raw
    frame folder (``None``: ``<out>/.poseforge/raw``); ``discard_raw``: delete it once the
    dataset is complete; ``quiet``: no progress bars or lines; ``log``: where progress
    lines go (``None``: stderr, prefixed ``poseforge render:``)."""

    workers: int | None = None
    device: str | None = None
    ground_truth: str = GROUND_TRUTH_METHODS[0]
    writers: int = 1
    blender: str | None = None
    backend: str = "local"
    backend_options: BackendOptions | Mapping[str, Any] | None = None
    raw: str | Path | None = None
    discard_raw: bool = False
    quiet: bool = False
    log: Log | None = None

    def __post_init__(self) -> None:
        _check_count("workers", self.workers, 1)
        _check_count("writers", self.writers, 0)
        _check_choice("device", self.device, DEVICE_CHOICES)
        _check_choice("ground_truth", self.ground_truth, GROUND_TRUTH_METHODS)

    def logger(self) -> Log:
        """The function progress lines go to (nothing when quiet)."""
        if self.quiet:
            return lambda line: None
        return self.log or (lambda line: print(f"poseforge render: {line}", file=sys.stderr))


@dataclass(frozen=True, kw_only=True)
class RecipeConfig:
    """What every dataset kind may change from its recipe (``None``: the recipe's value).

    ``template``: another recipe YAML; ``resolution``: ``(width, height)`` px;
    ``samples``: Cycles samples per pixel; ``seed``: of every random draw; ``depth``: the
    sensor depth model written to ``depth/`` (a name in
    :data:`pipeline.sensors.DEPTH_MODELS`) and ``depth_profile`` its sensor profile YAML;
    ``denoiser``: ``oidn`` | ``none``; ``objects``: catalog ids to render; ``extra``: any
    other dotted recipe keys, applied last (e.g. ``{"views.min_distance_m": 0.0}``)."""

    template: str | Path | None = None
    resolution: Sequence[int] | None = None
    samples: int | None = None
    seed: int | None = None
    depth: str | None = None
    depth_profile: str | Path | None = None
    denoiser: str | None = None
    objects: Sequence[str] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.resolution is not None and (len(self.resolution) != 2 or any(
                isinstance(v, bool) or not isinstance(v, int) or v <= 0 for v in self.resolution)):
            raise InputError(f"resolution must be (width, height) in positive pixels, not {self.resolution!r}")
        _check_count("samples", self.samples, 1)
        _check_choice("denoiser", self.denoiser, DENOISERS)
        if isinstance(self.objects, str):
            raise InputError(f"objects must be a list of catalog ids, not the string {self.objects!r}")

    def common_overrides(self) -> dict[str, Any]:
        """The dotted recipe keys of the shared fields (``None``: left alone)."""
        return {
            "camera.resolution": None if self.resolution is None else [int(v) for v in self.resolution],
            "render.samples": self.samples,
            "seed": self.seed,
            "output.depth_model": self.depth,
            "output.depth_profile": None if self.depth_profile is None else str(self.depth_profile),
        }

    def apply_denoiser(self, template: dict[str, Any]) -> dict[str, Any]:
        """``template`` with ``denoiser`` set on it (overrides skip ``None``, which here
        means "no denoiser"); returned for chaining."""
        if self.denoiser:
            template["render"]["denoiser"] = "OIDN" if self.denoiser == "oidn" else None
        return template

    def record_ids(self) -> list[str] | None:
        return None if self.objects is None else [str(r) for r in self.objects]


@dataclass(frozen=True, kw_only=True)
class BenchmarkConfig(RecipeConfig):
    """A ``render benchmark`` run's changes to ``scene_templates/benchmark.yaml``
    (``None``: the recipe's value), beside :class:`RecipeConfig`'s: ``views``: kept views
    per object; ``candidates``: camera candidates per object; ``visibility``: visible
    fractions in (0, 1]; ``split``: ``test`` | ``train`` | ``all`` records;
    ``require_reviewed``: refuse models whose frame or symmetry is unreviewed;
    ``objects_file``: objects to render, one per line (catalog id, source sha256 or
    Objaverse uid); ``from_dataset``: re-render what a ``dataset.json`` records (then no
    other recipe field may be set)."""

    views: int | None = None
    candidates: int | None = None
    visibility: Sequence[float] | None = None
    split: str | None = None
    require_reviewed: bool | None = None
    objects_file: str | Path | None = None
    from_dataset: str | Path | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_count("views", self.views, 1)
        _check_count("candidates", self.candidates, 1)
        _check_choice("split", self.split, ("test", "train", "all"))
        if self.visibility is not None and (not self.visibility or any(
                not 0.0 < float(v) <= 1.0 for v in self.visibility)):
            raise InputError(f"visibility levels must lie in (0, 1], not {self.visibility!r}")

    def overrides(self) -> dict[str, Any]:
        """The dotted ``benchmark.yaml`` keys this run sets (``None`` values: left alone;
        the order is the reproduction record's in ``dataset.json``)."""
        common = self.common_overrides()
        return {
            "views.n_views": self.views,
            "views.n_candidates": self.candidates,
            "visibility.levels": None if self.visibility is None else [float(v) for v in self.visibility],
            **common,
            "records.split": self.split,
            "records.require_reviewed": self.require_reviewed,
            **dict(self.extra),
        }

    def recipe_fields_set(self) -> list[str]:
        """The fields that choose the recipe or the objects and are set: ``from_dataset``
        takes all of them from the recorded dataset, so it refuses them."""
        return [f.name for f in fields(self)
                if f.name != "from_dataset" and getattr(self, f.name) not in (None, False) and getattr(self, f.name) != {}]


@dataclass(frozen=True, kw_only=True)
class DRConfig(RecipeConfig):
    """A ``render dr`` run's changes to ``scene_templates/dr.yaml`` (``None``: the
    recipe's value), beside :class:`RecipeConfig`'s: ``scenes`` per object, ``views``
    (camera poses) per scene, texture ``variants`` per scene drawn from a ``pool`` of
    generated ones, ``distractors`` per scene, ``placement``: ``physics`` | ``separated``;
    external inputs: ``variants_from`` (``DIR/<catalog_id>/*.glb|*.obj``),
    ``distractors_from`` (a BOP ``models/`` folder), ``textures_from`` (CC-Textures PBR sets)."""

    scenes: int | None = None
    views: int | None = None
    variants: int | None = None
    distractors: int | None = None
    pool: int | None = None
    placement: str | None = None
    variants_from: str | Path | None = None
    distractors_from: str | Path | None = None
    textures_from: str | Path | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, minimum in (("scenes", 1), ("views", 1), ("variants", 0), ("distractors", 0), ("pool", 1)):
            _check_count(name, getattr(self, name), minimum)
        _check_choice("placement", self.placement, ("physics", "separated"))

    def overrides(self) -> dict[str, Any]:
        """The dotted ``dr.yaml`` keys this run sets (``None`` values: left alone)."""
        return {
            "scenes_per_object": self.scenes,
            "views.n_views": self.views,
            "variants.n": self.variants,
            "distractors.n": self.distractors,
            "variants.pool": self.pool,
            "placement.mode": self.placement,
            **self.common_overrides(),
            **dict(self.extra),
        }
