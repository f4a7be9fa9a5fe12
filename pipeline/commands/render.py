"""``poseforge render benchmark`` / ``render dr``: the flags → :mod:`pipeline.api` configs.

``render benchmark``: catalog → ObjaversePose-style BOP test set
(:func:`pipeline.api.render_benchmark`); ``render dr``: catalog → domain-randomized BOP
``train_pbr`` fine-tuning set (:func:`pipeline.api.render_dr`). Both are resumable:
re-running the same command skips finished raw frames (kept in ``<out>/.poseforge/raw``
unless ``--raw`` says elsewhere) and finished BOP scenes; the run's summary is
``<out>/render_summary.json``. The flags are the configs' fields
(:class:`~pipeline.api.BenchmarkConfig`, :class:`~pipeline.api.DRConfig`,
:class:`~pipeline.api.JobConfig`); each job backend's options become
``--<backend>-<option>`` flags (:class:`pipeline.jobs.backends.BackendOptions`).
"""
from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from ..api.config import BenchmarkConfig, DRConfig, JobConfig
from ..api.render import STATE_DIR, SUMMARY_FILE, RenderResult, render_benchmark, render_dr
from ..core.errors import InputError
from ..jobs.backends import BACKENDS
from ..jobs.devices import DEVICE_CHOICES
from ..scene.raw_frame import GROUND_TRUTH_METHODS
from ..sensors import DEPTH_MODELS

__all__ = ["STATE_DIR", "SUMMARY_FILE", "add_parser", "run", "run_dr"]


def parse_resolution(text: str) -> list:
    """``"640x480"`` → ``[640, 480]``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution must look like 640x480, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"resolution must be positive, got {text!r}")
    return [w, h]


def parse_levels(text: str) -> list:
    """``"1,0.75,0.5,0.25"`` → visible fractions in (0, 1]."""
    try:
        levels = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"visibility levels must be numbers like 1,0.75,0.5, got {text!r}") from None
    if not levels or any(not 0.0 < v <= 1.0 for v in levels):
        raise argparse.ArgumentTypeError(f"visibility levels must lie in (0, 1], got {text!r}")
    return levels


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _non_negative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected zero or a positive number, got {text!r}")
    return v


def _add_job_arguments(b) -> None:
    """Flags every render subcommand shares (denoiser, seed, depth model, objects,
    workers and backend, raw frames, quiet)."""
    b.add_argument("--denoiser", choices=("oidn", "none"), help="OpenImageDenoise or none (template: oidn)")
    b.add_argument("--seed", type=int, metavar="S", help="seed of every random draw (0)")
    b.add_argument("--depth", choices=DEPTH_MODELS.names(), help="sensor depth model written to depth/ (template: parametric D415 for benchmark, ideal for dr)")
    b.add_argument("--depth-profile", metavar="YAML", help="sensor profile of the depth model (default D415)")
    b.add_argument("--objects", metavar="IDS", help="comma-separated catalog ids to render (default: every record; benchmark: of --split)")
    b.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                   help="Blender worker processes (default: 1 on the CPU, one per GPU on a GPU device)")
    b.add_argument("--device", choices=DEVICE_CHOICES, default=None,
                   help="Cycles device: auto = best GPU backend (optix > cuda > hip > oneapi > metal), else the CPU "
                        "with one line saying so (default: template render.device, auto)")
    b.add_argument("--ground-truth", choices=GROUND_TRUTH_METHODS, default=GROUND_TRUTH_METHODS[0],
                   help="depth, masks and ids by Embree ray casting of the scene's meshes beside the RGB render "
                        "(default: no ground-truth renders) or by 1-spp Cycles renders on the CPU (cycles; depth "
                        "equal within a micrometre, a few silhouette pixels per million differ)")
    b.add_argument("--writers", type=_non_negative_int, default=1, metavar="N",
                   help="processes writing finished scenes while others render (1; 0 = write after rendering)")
    b.add_argument("--blender", metavar="PATH",
                   help="a Blender binary to run workers with (default: the bpy module of this Python)")
    _add_backend_arguments(b)
    b.add_argument("--raw", metavar="DIR", help=f"where raw frames go (default: OUT/{STATE_DIR}/raw)")
    b.add_argument("--discard-raw", action="store_true",
                   help="delete the raw frames once the dataset is complete (a later re-run renders again)")
    b.add_argument("--quiet", action="store_true", help="no progress output")


def _backend_option_fields(name: str) -> list[dataclasses.Field]:
    return list(dataclasses.fields(BACKENDS.load(name).options_class))


def _backend_flag(name: str, option: str) -> tuple[str, str]:
    """``(flag, dest)`` of backend ``name``'s option ``option``: ``--ray-num-cpus``, ``ray_num_cpus``."""
    return f"--{name}-{option}".replace("_", "-"), f"{name}_{option}".replace("-", "_")


def _add_backend_arguments(b) -> None:
    """``--backend`` and one ``--<backend>-<option>`` flag per field of each registered
    backend's options (their help, metavar and type are the field's metadata)."""
    b.add_argument("--backend", choices=BACKENDS.names(), default="local",
                   help="where the workers run: " + "; ".join(f"{e.name}: {e.summary}" for e in BACKENDS.values()))
    for name in BACKENDS:
        for f in _backend_option_fields(name):
            flag, dest = _backend_flag(name, f.name)
            b.add_argument(flag, dest=dest, type=f.metadata.get("type", str), metavar=f.metadata.get("metavar"),
                           help=f.metadata.get("help"))


def backend_options(args: argparse.Namespace) -> dict[str, Any]:
    """The chosen backend's option flags, as the mapping it parses itself; a flag of
    another backend is refused (it would be ignored)."""
    chosen: dict[str, Any] = {}
    for name in BACKENDS:
        for f in _backend_option_fields(name):
            flag, dest = _backend_flag(name, f.name)
            value = getattr(args, dest, None)
            if value is None:
                continue
            if name != args.backend:
                raise InputError(f"{flag} is an option of --backend {name}, not of --backend {args.backend}")
            chosen[f.name] = value
    return chosen


def _add_io_arguments(parser, template_name: str) -> None:
    """The catalog, output and recipe arguments every render kind takes."""
    parser.add_argument("--catalog", required=True, metavar="DIR", help="catalog folder (from `poseforge ingest`)")
    parser.add_argument("--out", required=True, metavar="DIR", help="dataset folder to write")
    parser.add_argument("--template", metavar="YAML", help=f"recipe (default: scene_templates/{template_name})")


def _add_image_arguments(parser) -> None:
    parser.add_argument("--resolution", type=parse_resolution, metavar="WxH", help="image size, e.g. 640x480")
    parser.add_argument("--samples", type=_positive_int, metavar="N", help="Cycles samples per pixel (16)")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("render", help="render synthetic datasets with Blender (benchmark, DR fine-tuning sets)",
                              description="Render synthetic datasets with persistent Blender workers.")
    sub = p.add_subparsers(dest="render_command", metavar="KIND")
    b = sub.add_parser(
        "benchmark",
        help="render an ObjaversePose-style BOP test set of a catalog",
        description=("Plan the ObjaversePose benchmark of a catalog (cameras on the upper hemisphere, kept views, "
                     "occlusion levels, procedural support materials, lights), render it with Blender (RGB by Cycles, "
                     "ground-truth depth and masks), and write a BOP scenewise dataset with the ObjaversePose extras. "
                     "Re-running resumes: finished frames and scenes are skipped. Defaults come from "
                     "scene_templates/benchmark.yaml."),
    )
    _add_io_arguments(b, "benchmark.yaml")
    b.add_argument("--views", type=_positive_int, metavar="N", help="kept views per object (template: 20)")
    b.add_argument("--candidates", type=_positive_int, metavar="N", help="camera candidates per object (500)")
    b.add_argument("--visibility", type=parse_levels, metavar="LIST", help="visible fractions, e.g. 1,0.75,0.5,0.25")
    b.add_argument("--split", choices=("test", "train", "all"),
                   help="catalog records to render: the held-out test records (template default), train, or all")
    b.add_argument("--require-reviewed", action="store_true", default=None,
                   help="refuse to render models whose canonical frame or symmetry is still auto (unreviewed)")
    b.add_argument("--objects-file", metavar="LIST",
                   help="objects to render, one per line: catalog id, source sha256 or Objaverse uid (# comments)")
    b.add_argument("--from-dataset", metavar="DATASET_JSON",
                   help="re-render the benchmark a dataset.json records (its recipe, seed, assets; every model must "
                        "have the recorded sha256); recipe flags are refused with it")
    _add_image_arguments(b)
    _add_job_arguments(b)
    b.set_defaults(func=run)
    add_dr_parser(sub)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def add_dr_parser(sub) -> None:
    """``render dr``: domain-randomized fine-tuning sets (the OnePoseViaGen recipe)."""
    d = sub.add_parser(
        "dr",
        help="render domain-randomized BOP train_pbr fine-tuning sets (OnePoseViaGen recipe)",
        description=("Per novel catalog object: scenes holding the original and texture variants of it drawn from a "
                     "pool (baked procedural textures, recolourings, or external textured meshes from --variants-from, "
                     "aligned and shape-checked; each its own BOP obj_id and model), distractors (BOP models from "
                     "--distractors-from at their own size, catalog objects, target-sized primitives) dropped with "
                     "rigid-body physics onto a floor inside walls (CC-Textures sets from --textures-from, else "
                     "procedural materials), random lights, and cameras on a shell around the targets chosen so every "
                     "target is visible; rendered with Blender (RGB, depth, masks) into a BOP train_pbr split. "
                     "Re-running resumes. Defaults come from scene_templates/dr.yaml (400 scenes x 100 views = 40k "
                     "images per object)."),
    )
    _add_io_arguments(d, "dr.yaml")
    d.add_argument("--scenes", type=_positive_int, metavar="N", help="scenes per object (template: 400)")
    d.add_argument("--views", type=_positive_int, metavar="N", help="camera poses per scene (100, at most 1000)")
    d.add_argument("--variants", type=_non_negative_int, metavar="N", help="texture variants per object (3)")
    d.add_argument("--distractors", type=_non_negative_int, metavar="N", help="distractors per scene (10)")
    d.add_argument("--pool", type=_positive_int, metavar="N",
                   help="generated texture variants per object, drawn from per scene (template: 8)")
    d.add_argument("--variants-from", metavar="DIR",
                   help="external textured variants: DIR/<catalog_id>/*.glb|*.obj (aligned, shape-checked)")
    d.add_argument("--distractors-from", metavar="BOP_MODELS_DIR",
                   help="a BOP dataset's models/ folder (models_info.json + obj_*.ply in mm) as distractors")
    d.add_argument("--textures-from", metavar="DIR",
                   help="CC-Textures/ambientCG PBR sets (DIR/<material>/*_Color, *_Roughness, *_NormalGL) for floor and walls")
    d.add_argument("--placement", choices=("physics", "separated"),
                   help="physics: dropped with rigid bodies (template default); separated: footprints apart")
    _add_image_arguments(d)
    _add_job_arguments(d)
    d.set_defaults(func=run_dr)


def job_config(args: argparse.Namespace) -> JobConfig:
    """The job flags as a :class:`~pipeline.api.JobConfig`."""
    return JobConfig(workers=args.workers, device=args.device, ground_truth=args.ground_truth, writers=args.writers,
                     blender=args.blender, backend=args.backend, backend_options=backend_options(args), raw=args.raw,
                     discard_raw=args.discard_raw, quiet=args.quiet)


def _recipe_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The flags every kind shares, as :class:`~pipeline.api.config.RecipeConfig` fields."""
    objects = [r.strip() for r in args.objects.split(",") if r.strip()] if args.objects else None
    return {"template": args.template, "resolution": args.resolution, "samples": args.samples, "seed": args.seed,
            "depth": args.depth, "depth_profile": args.depth_profile, "denoiser": args.denoiser, "objects": objects}


def benchmark_config(args: argparse.Namespace) -> BenchmarkConfig:
    """The ``render benchmark`` flags as a :class:`~pipeline.api.BenchmarkConfig`."""
    return BenchmarkConfig(**_recipe_fields(args), views=args.views, candidates=args.candidates,
                           visibility=args.visibility, split=args.split, require_reviewed=args.require_reviewed,
                           objects_file=args.objects_file, from_dataset=args.from_dataset)


def dr_config(args: argparse.Namespace) -> DRConfig:
    """The ``render dr`` flags as a :class:`~pipeline.api.DRConfig`."""
    return DRConfig(**_recipe_fields(args), scenes=args.scenes, views=args.views, variants=args.variants,
                    distractors=args.distractors, pool=args.pool, placement=args.placement,
                    variants_from=args.variants_from, distractors_from=args.distractors_from,
                    textures_from=args.textures_from)


def template_overrides(args: argparse.Namespace) -> dict:
    """The dotted ``benchmark.yaml`` keys the flags set (``None`` values are left alone)."""
    return benchmark_config(args).overrides()


def dr_template_overrides(args: argparse.Namespace) -> dict:
    """The dotted ``dr.yaml`` keys the ``render dr`` flags set (``None`` left alone)."""
    return dr_config(args).overrides()


def _print_outcome(result: RenderResult, extra_counts: str = "") -> int:
    """The closing lines of a run; exit status 0 when every planned image was rendered and written."""
    s = result.summary
    print(f"poseforge render {result.kind}: {s.images_written} of {s.images_planned} images in {result.out} "
          f"({len(s.render_failures)} render failures, {len(s.failed_frames)} annotation failures"
          f"{extra_counts} — see report.md)")
    t = s.seconds_per_image
    print(f"  seconds per image: planning {t.planning:.3f}, rendering {t.rendering:.3f} "
          f"(wall x workers {t.rendering_wall:.3f}), annotating {t.annotating:.3f}, writing {t.writing:.3f}")
    return 0 if result.complete else 1


def run(args: argparse.Namespace) -> int:
    """``poseforge render benchmark``."""
    config = benchmark_config(args)
    given = config.recipe_fields_set() if config.from_dataset else []
    if given:
        flags = ", ".join(f"--{name.replace('_', '-')}" for name in given)
        raise InputError(f"--from-dataset re-renders the recorded recipe and objects; drop {flags}", args.from_dataset)
    result = render_benchmark(args.catalog, args.out, config, job_config(args))
    s = result.summary
    return _print_outcome(result, f", {s.missed_visibility} frames off their visibility level, "
                                  f"{s.unreachable_visibility} levels unreachable")


def run_dr(args: argparse.Namespace) -> int:
    """``poseforge render dr``."""
    return _print_outcome(render_dr(args.catalog, args.out, dr_config(args), job_config(args)))
