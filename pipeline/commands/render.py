"""``poseforge render benchmark``: catalog → ObjaversePose-style BOP test set.

plan (:func:`pipeline.planning.benchmark.plan_benchmark`) → render raw frames with
persistent Blender workers (:func:`pipeline.jobs.render_frames`) → annotate and write
the BOP dataset (:func:`pipeline.bop.writer.write_benchmark_dataset`) → summary.

Everything is resumable: re-running the same command skips finished raw frames (kept
in ``<out>/.poseforge/raw`` unless ``--raw`` says elsewhere) and finished BOP scenes.
The plan itself is saved as ``<out>/.poseforge/plan.json`` and the job's summary as
``<out>/render_summary.json``.

``poseforge render dr``: catalog → domain-randomized BOP ``train_pbr`` fine-tuning set
(:func:`pipeline.planning.dr.plan_dr` → the same render job →
:func:`pipeline.bop.dr_writer.write_dr_dataset`), resumable the same way; its recipe is
kept as ``<out>/.poseforge/plan_dr.json`` (the specs are re-planned, deterministically).
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError
from ..io_utils import write_json
from ..jobs.backends import BACKENDS
from ..jobs.devices import DEVICE_CHOICES
from ..jobs.worker_process import check_renderer
from ..sensors import DEPTH_MODELS

if TYPE_CHECKING:  # the job and planning modules are imported when a run starts
    from ..jobs.runner import RenderSummary
    from ..jobs.summary import RunSummary
    from ..planning.plan import RecipePlan
    from ..scene_spec import SceneSpec

#: Progress lines of a run (nothing with ``--quiet``).
Log = Callable[[str], None]

STATE_DIR = ".poseforge"
SUMMARY_FILE = "render_summary.json"

#: ``render dr`` renders in jobs of whole scenes of about this many images (memory: a
#: default DR set holds 40k specs per object).
DR_RENDER_CHUNK_IMAGES = 2000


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
                        "with a warning (template render.device, default cpu)")
    b.add_argument("--ground-truth", choices=("cycles", "raycast"), default="cycles",
                   help="depth, masks and ids by 1-spp Cycles renders on the CPU (default) or by Embree ray casting "
                        "of the same meshes (no ground-truth renders; equal within a micrometre)")
    b.add_argument("--writers", type=_non_negative_int, default=1, metavar="N",
                   help="processes writing finished scenes while others render (1; 0 = write after rendering)")
    b.add_argument("--blender", metavar="PATH",
                   help="a Blender binary to run workers with (default: the bpy module of this Python)")
    b.add_argument("--backend", choices=BACKENDS.names(), default="local",
                   help="local worker processes, or a Ray cluster (needs the ray package and a shared filesystem)")
    b.add_argument("--ray-address", metavar="ADDR", help="Ray cluster address (default: ray.init()'s)")
    b.add_argument("--ray-num-cpus", type=float, metavar="N", help="CPUs Ray reserves per worker (Ray's default 1)")
    b.add_argument("--ray-num-gpus", type=float, metavar="N",
                   help="GPUs Ray reserves per worker (default: 1 on a GPU device, else 0)")
    b.add_argument("--raw", metavar="DIR", help=f"where raw frames go (default: OUT/{STATE_DIR}/raw)")
    b.add_argument("--discard-raw", action="store_true",
                   help="delete the raw frames once the dataset is complete (a later re-run renders again)")
    b.add_argument("--quiet", action="store_true", help="no progress output")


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


def template_overrides(args: argparse.Namespace) -> dict:
    """The dotted template keys the CLI flags set (``None`` values are left alone;
    ``--denoiser`` is set on the template itself, since ``none`` is a ``None``)."""
    return {
        "views.n_views": args.views,
        "views.n_candidates": args.candidates,
        "visibility.levels": args.visibility,
        "camera.resolution": args.resolution,
        "render.samples": args.samples,
        "seed": args.seed,
        "output.depth_model": args.depth,
        "output.depth_profile": args.depth_profile,
        "records.split": getattr(args, "split", None),
        "records.require_reviewed": getattr(args, "require_reviewed", None),
    }


#: Flags that choose the recipe or the objects: ``--from-dataset`` takes them from the
#: recorded dataset, so giving them too is refused rather than silently ignored.
RECIPE_FLAGS = ("template", "views", "candidates", "visibility", "resolution", "samples", "seed", "depth",
                "depth_profile", "denoiser", "objects", "objects_file", "split", "require_reviewed")


def _plan_benchmark_run(args: argparse.Namespace, record_ids: list[str] | None) -> RecipePlan:
    """The plan of a ``render benchmark`` run, its reproduction record attached
    (``plan.metadata["reproduce"]``, copied into ``dataset.json``)."""
    from ..assets.catalog import Catalog
    from ..planning.benchmark import (
        DEFAULT_TEMPLATE,
        load_template,
        plan_benchmark,
        plan_from_dataset,
        read_objects_file,
        reproduction_record,
        template_sha256,
    )

    if args.from_dataset:
        given = [f"--{f.replace('_', '-')}" for f in RECIPE_FLAGS if getattr(args, f, None) not in (None, False)]
        if given:
            raise InputError(f"--from-dataset re-renders the recorded recipe and objects; drop {', '.join(given)}",
                             args.from_dataset)
        plan, old = plan_from_dataset(args.from_dataset, args.catalog)
        record = reproduction_record(plan, old["template"], old["cli_overrides"])
        record["from_dataset"] = str(Path(args.from_dataset).resolve())
        plan.metadata["reproduce"] = record
        return plan
    catalog = Catalog.load(args.catalog)
    if args.objects_file:
        if record_ids is not None:
            raise InputError("give --objects or --objects-file, not both", args.objects_file)
        record_ids = read_objects_file(args.objects_file, catalog)
    template_path = Path(args.template) if args.template else DEFAULT_TEMPLATE
    template = _with_denoiser(load_template(template_path), args)
    overrides = template_overrides(args)
    plan = plan_benchmark(catalog, template=template, overrides=overrides, record_ids=record_ids)
    # the shipped recipe is named as shipped (the same in every checkout or install); a user's by its path
    path = str(template_path.resolve()) if args.template else f"scene_templates/{template_path.name}"
    source = {"name": template_path.name, "path": path, "sha256": template_sha256(template_path),
              "shipped": not args.template}
    cli = {**overrides, **({"render.denoiser": template["render"]["denoiser"]} if args.denoiser else {})}
    plan.metadata["reproduce"] = reproduction_record(plan, source, cli)
    return plan


def _per_image(seconds: float, n: int) -> float:
    return seconds / n if n else 0.0


def _run_summary(plan: RecipePlan, summary: RenderSummary, report: dict[str, Any], args: argparse.Namespace, t_plan: float,
                 t_write_dataset: float, t_start: float) -> RunSummary:
    """The ``render_summary.json`` of a render run (per-image seconds, wall times, job)
    from the merged job ``summary`` and the dataset writer's ``report`` (its
    ``report.json``: a file format, read as a dict)."""
    from ..jobs.summary import RunSummary, SecondsPerImage, WallTimes, job_digest

    n_new = summary.rendered
    timing = report.get("timing_s", {})
    n_written = int(timing.get("images", 0))
    split = {
        "planning": _per_image(t_plan, len(plan.specs)),
        "rendering": _per_image(summary.seconds["build"] + summary.seconds["render"], n_new),
        "rendering_wall": _per_image(summary.wall_s * summary.workers, n_new),
        "annotating": _per_image(timing.get("annotating", 0.0) + timing.get("sensor", 0.0), n_written),
        "writing": _per_image(summary.seconds["write"], n_new)
                   + _per_image(timing.get("writing", 0.0) + timing.get("reading", 0.0), n_written),
    }
    return RunSummary(
        images_planned=len(plan.specs),
        images_rendered=n_new,
        images_skipped=summary.skipped,
        images_written=report.get("images_written"),
        render_failures=summary.failures,
        failed_frames=report.get("failed_frames", []),
        missing_frames=report.get("missing_frames", []),
        unreachable_visibility=len(report.get("unreachable_visibility", [])),
        missed_visibility=len(report.get("missed_visibility", [])),
        seconds_per_image=SecondsPerImage(**{k: round(v, 4) for k, v in split.items()}),
        wall_s=WallTimes(planning=round(t_plan, 3), rendering=round(summary.wall_s, 3),
                         dataset=round(t_write_dataset, 3), total=round(time.perf_counter() - t_start, 3)),
        render_job=job_digest(summary),
        workers=summary.workers,
        backend=args.backend,
        render_device=summary.device,
        warnings=summary.warnings,
        overlap=report.get("overlap"),
    )


def _scene_chunks(plan: RecipePlan, chunk_images: int | None) -> list[list[SceneSpec]]:
    """The plan's specs in runs of whole scenes of about ``chunk_images`` (None: one run)."""
    if not chunk_images:
        return [plan.specs]
    chunks: list[list[SceneSpec]] = []
    current: list[SceneSpec] = []
    for _, specs in sorted(plan.scenes().items()):
        current += specs
        if len(current) >= chunk_images:
            chunks.append(current)
            current = []
    return chunks + ([current] if current else [])


def _render_and_write(args: argparse.Namespace, plan: RecipePlan, writer: Callable[..., dict[str, Any]], out: Path,
                      raw_root: Path, log: Log,
                      chunk_images: int | None = None) -> tuple[RenderSummary, dict[str, Any], float]:
    """Render every spec of ``plan`` (resumable), then ``writer(plan, raw_root, out, ...)``
    the BOP dataset. Returns ``(render summary, writer report, seconds writing)``; the
    report (the writer's ``report.json``) gains ``overlap``, the scenes written beside
    the renderers (:class:`~pipeline.jobs.scene_writer.OverlapReport` as a dict), whose
    timings are added to its ``timing_s``.
    ``chunk_images``: render in successive jobs of whole scenes of about this many images,
    so only one chunk's spec dicts are held at a time (large DR sets)."""
    from ..bop.writer import write_benchmark_dataset
    from ..jobs import render_frames
    from ..jobs.progress import Progress, format_duration
    from ..jobs.scene_writer import SceneWriterPool
    from ..jobs.summary import merge_render_summaries

    # --- render, and write each scene as soon as its frames are done ------------------
    options = None
    if args.backend == "ray":
        options = {k: v for k, v in (("address", args.ray_address), ("num_cpus", args.ray_num_cpus),
                                     ("num_gpus", args.ray_num_gpus)) if v is not None}
    device = args.device or (plan.template.get("render") or {}).get("device") or "cpu"
    # The scene folders are the benchmark writer's for DR sets too (dr adds root files only).
    pool = SceneWriterPool(write_benchmark_dataset, plan, raw_root, out, processes=args.writers,
                           options={"depth_model": args.depth, "depth_profile": args.depth_profile}) if args.writers else None
    try:
        summary = merge_render_summaries([
            render_frames([s.to_dict() for s in chunk], raw_root, workers=args.workers, blender=args.blender,
                          backend=args.backend, progress=not args.quiet, backend_options=options, device=device,
                          on_scene_done=pool.submit if pool else None, ground_truth=args.ground_truth)
            for chunk in _scene_chunks(plan, chunk_images)])
        overlap = pool.join() if pool is not None else None
    finally:
        if pool:
            pool.close()
    for warning in summary.warnings:
        log(f"warning: {warning}")
    log(f"rendered {summary.rendered} images, {summary.skipped} already done, {len(summary.failures)} failed "
        f"({format_duration(summary.wall_s)})"
        + (f"; {overlap.scenes_written} scenes written meanwhile" if overlap is not None else ""))

    # --- annotate + write -------------------------------------------------------------
    t0 = time.perf_counter()
    bar = Progress(len(plan.scenes()), label="write", enabled=not args.quiet, unit="scenes")
    report = writer(
        plan, raw_root, out, depth_model=args.depth, depth_profile=args.depth_profile,
        render_failures=[{"key": f.key, "reason": f.error, "attempts": f.attempts} for f in summary.failures],
        progress=lambda done, total: bar.update(done),
    )
    t_write_dataset = time.perf_counter() - t0
    if overlap is not None:  # scenes written beside the renderers: their work counts per image too
        report["overlap"] = overlap.to_dict()
        timing = report.setdefault("timing_s", {})
        for k, v in overlap.timing_s.items():
            timing[k] = timing.get(k, 0) + v
    return summary, report, t_write_dataset


def _job_context(args: argparse.Namespace, out: Path) -> tuple[Path, Path, Log, list[str] | None]:
    """``(state folder, raw frame root, log function, selected record ids or None)``."""
    state = out / STATE_DIR
    # Absolute: Blender workers run in another working directory.
    raw_root = Path(args.raw).resolve() if args.raw else state / "raw"
    log = (lambda *a: None) if args.quiet else (lambda msg: print(f"poseforge render: {msg}", file=sys.stderr))
    record_ids = [r.strip() for r in args.objects.split(",") if r.strip()] if args.objects else None
    return state, raw_root, log, record_ids


def _with_denoiser(template: dict, args: argparse.Namespace) -> dict:
    """``--denoiser`` is set on the template itself: overrides skip ``None`` ("no denoiser")."""
    if args.denoiser:
        template["render"]["denoiser"] = "OIDN" if args.denoiser == "oidn" else None
    return template


# --- one driver for every recipe ------------------------------------------------------
@dataclass(frozen=True)
class RenderRecipe:
    """What differs between the render kinds; :func:`drive` does the rest (context,
    timed planning, the render job, the dataset writer, the summary, the outcome).

    ``plan(args, out, state, record_ids)``: the :class:`~pipeline.planning.plan.RecipePlan`;
    ``nothing_selected(args, plan)``: why nothing was planned when no object failed;
    ``keep(plan, state, t_plan, log)``: save what a resume needs and log the plan;
    ``write(plan, raw_root, out, **options)``: the dataset writer (its report);
    ``chunk_images``: render in jobs of whole scenes of about this many images (None: one
    job); ``outcome(result)``: the recipe's extra counts for the closing line (``result``:
    the run's :class:`~pipeline.jobs.summary.RunSummary`)."""

    name: str
    plan: Callable[[argparse.Namespace, Path, Path, list[str] | None], RecipePlan]
    nothing_selected: Callable[[argparse.Namespace, RecipePlan], str]
    keep: Callable[[RecipePlan, Path, float, Log], None]
    write: Callable[..., dict[str, Any]]
    chunk_images: int | None = None
    outcome: Callable[[RunSummary], str] = lambda result: ""


def drive(args: argparse.Namespace, recipe: RenderRecipe) -> int:
    """Plan, render (resumable), write and summarize one render run of ``recipe``.
    Returns the exit status: 0 when every planned image was rendered and written."""
    t_start = time.perf_counter()
    # Absolute: the workers run in another working directory (and the DR specs name the
    # variant models by path).
    out = Path(args.out).resolve()
    if args.backend == "local":  # a cluster's nodes have their own Blender; this machine may not
        check_renderer(args.blender)  # before planning: a missing Blender is one line, not a dead worker
    state, raw_root, log, record_ids = _job_context(args, out)

    t0 = time.perf_counter()
    plan = recipe.plan(args, out, state, record_ids)
    t_plan = time.perf_counter() - t0
    if not plan.specs:
        reasons = "; ".join(f"{f['catalog_id']}: {f['reason']}" for f in plan.failures[:3])
        raise InputError(f"nothing to render ({reasons or recipe.nothing_selected(args, plan)})", args.catalog)
    recipe.keep(plan, state, t_plan, log)

    summary, report, t_write_dataset = _render_and_write(args, plan, recipe.write, out, raw_root, log,
                                                         chunk_images=recipe.chunk_images)

    result = _run_summary(plan, summary, report, args, t_plan, t_write_dataset, t_start)
    write_json(out / SUMMARY_FILE, result.to_dict())
    if result.complete and args.discard_raw:
        shutil.rmtree(raw_root, ignore_errors=True)
    s = result.seconds_per_image
    print(f"poseforge render {recipe.name}: {report.get('images_written')} of {len(plan.specs)} images in {out} "
          f"({len(summary.failures)} render failures, {len(result.failed_frames)} annotation failures"
          f"{recipe.outcome(result)} — see report.md)")
    print(f"  seconds per image: planning {s.planning:.3f}, rendering {s.rendering:.3f} "
          f"(wall x workers {s.rendering_wall:.3f}), annotating {s.annotating:.3f}, writing {s.writing:.3f}")
    return 0 if result.complete else 1


# --- render benchmark -----------------------------------------------------------------
def _keep_benchmark_plan(plan: RecipePlan, state: Path, t_plan: float, log: Log) -> None:
    selection = plan.metadata.get("selection") or {}
    plan.save(state / "plan.json")
    log(f"planned {len(plan.specs)} images of {len(plan.objects)} objects in {t_plan:.1f} s"
        + (f" ({len(plan.failures)} objects could not be planned)" if plan.failures else ""))
    if selection.get("excluded_by_split"):
        log(f"warning: {len(selection['excluded_by_split'])} requested objects are not in split "
            f"{selection['split']!r} and are not rendered: {', '.join(selection['excluded_by_split'][:10])} (see --split)")
    if plan.metadata.get("unreviewed"):
        log(f"warning: {len(plan.metadata['unreviewed'])} of {len(plan.objects)} models are not reviewed (frame or "
            "symmetry provenance auto); listed in dataset.json and report.md (--require-reviewed refuses them)")


def _no_benchmark_record(args: argparse.Namespace, plan: RecipePlan) -> str:
    split = (plan.metadata.get("selection") or {}).get("split", "test")
    return f"no catalog record in split {split!r}; see --split"


def _write_benchmark(plan: RecipePlan, raw_root: Path, out: Path, **options: Any) -> dict[str, Any]:
    """The benchmark writer and the canonical pair list; its report (``report.json``)."""
    from ..bop.writer import write_benchmark_dataset
    from ..evaluation.references import write_pair_list

    result = write_benchmark_dataset(plan, raw_root, out, **options)
    if options.get("finalize", True):
        write_pair_list(out)  # the canonical relative-rotation pairs, for external pairwise methods
    return result


def _benchmark_outcome(result: RunSummary) -> str:
    return (f", {result.missed_visibility} frames off their visibility level, "
            f"{result.unreachable_visibility} levels unreachable")


BENCHMARK_RECIPE = RenderRecipe(
    name="benchmark",
    plan=lambda args, out, state, record_ids: _plan_benchmark_run(args, record_ids),
    nothing_selected=_no_benchmark_record,
    keep=_keep_benchmark_plan,
    write=_write_benchmark,
    outcome=_benchmark_outcome,
)


def run(args: argparse.Namespace) -> int:
    """``poseforge render benchmark``."""
    return drive(args, BENCHMARK_RECIPE)


# --- render dr ------------------------------------------------------------------------
def dr_template_overrides(args: argparse.Namespace) -> dict:
    """The dotted DR template keys the ``render dr`` flags set (``None`` left alone)."""
    return {
        "scenes_per_object": args.scenes,
        "views.n_views": args.views,
        "variants.n": args.variants,
        "distractors.n": args.distractors,
        "variants.pool": getattr(args, "pool", None),
        "placement.mode": getattr(args, "placement", None),
        "camera.resolution": args.resolution,
        "render.samples": args.samples,
        "seed": args.seed,
        "output.depth_model": args.depth,
        "output.depth_profile": args.depth_profile,
    }


def _plan_dr_run(args: argparse.Namespace, out: Path, state: Path, record_ids: list[str] | None) -> RecipePlan:
    from ..planning.dr import TEXTURED_MODELS_DIR, load_dr_template, plan_dr

    template = _with_denoiser(load_dr_template(args.template), args)
    return plan_dr(args.catalog, out / TEXTURED_MODELS_DIR, template=template, overrides=dr_template_overrides(args),
                   record_ids=record_ids, variants_from=args.variants_from, distractors_from=args.distractors_from,
                   textures_from=args.textures_from, state_dir=state, blender=args.blender)


def _keep_dr_plan(plan: RecipePlan, state: Path, t_plan: float, log: Log) -> None:
    # The specs are re-planned deterministically on resume; only the recipe is kept (a
    # default set holds 40k specs per object).
    write_json(state / "plan_dr.json", {"metadata": plan.metadata, "template": plan.template,
                                        "objects": plan.objects, "failures": plan.failures})
    log(f"planned {len(plan.specs)} images of {plan.metadata['n_objects']} objects "
        f"({len(plan.objects)} target models) in {t_plan:.1f} s"
        + (f" ({len(plan.failures)} objects could not be planned)" if plan.failures else ""))


def _write_dr(plan: RecipePlan, raw_root: Path, out: Path, **options: Any) -> dict[str, Any]:
    """The DR writer; its report (``report.json``)."""
    from ..bop.dr_writer import write_dr_dataset

    return write_dr_dataset(plan, raw_root, out, **options)


DR_RECIPE = RenderRecipe(
    name="dr",
    plan=_plan_dr_run,
    nothing_selected=lambda args, plan: "no catalog record selected",
    keep=_keep_dr_plan,
    write=_write_dr,
    chunk_images=DR_RENDER_CHUNK_IMAGES,
)


def run_dr(args: argparse.Namespace) -> int:
    """``poseforge render dr``."""
    return drive(args, DR_RECIPE)
