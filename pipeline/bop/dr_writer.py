"""BOP ``train_pbr``-style writer of DR fine-tuning sets: :func:`write_dr_dataset`.

The scene folders, models, ``camera.json``, resume and report are the benchmark
writer's (:func:`pipeline.bop.writer.write_benchmark_dataset`, layout there), on the
split ``train_pbr``; this adds what a render-and-compare refiner needs to tell the
texture variants apart::

    models/models_info.json          # one entry per target model: original + variants
    models/obj_XXXXXX.ply            # coloured BOP PLY (mm, x y z nx ny nz rgba) per model
    models_textured/obj_XXXXXX.glb   # the textured model (canonical frame, metres)
    models_textured/obj_XXXXXX.json  # what it was made from (source, sha256, kind, params)
    models/models_variants.json      # {"<obj_id>": {base_obj_id, catalog_id, variant,
                                     #   kind, params, glb}}  (variant 0 = the original)
    dataset.json                     # + "variants" (the same), "textured_models_dir",
                                     #   "variant_rejections" (external files not used, why),
                                     #   "sources" (--variants-from / --distractors-from /
                                     #   --textures-from and what was unusable in them),
                                     #   "placement" (mode, per-scene physics check),
                                     #   "target_visibility" (distribution per target and image)
    report.md                        # + the same sections, in words

In the sidecar ``scene_objaversepose.json`` each target also says which variant it is
(``base_obj_id``, ``variant``, ``variant_kind``); ``occlusion_level`` is 0 (no occlusion is
planned in DR sets; ``visib_fract_measured`` is the measured one) and
``test_targets_bop19.json`` lists the annotated instances with visib_fract >= 0.1.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.io_utils import read_json, write_json
from ..planning.dr import TEXTURED_MODELS_DIR
from ..planning.plan import DRMetadata, RecipePlan
from . import schema
from .schema import SIDECAR_FILE
from .writer import report_markdown, write_dataset_files, write_report

VARIANTS_FILE = "models/models_variants.json"
EXTRAS_HEADING = "## Targets' visibility (per target instance and image)"


def variants_table(plan: RecipePlan, out_dir: str | Path) -> dict[str, dict]:
    """``{"<obj_id>": {base_obj_id, catalog_id, variant, kind, params, glb}}`` of the
    plan's target models (``glb`` relative to ``out_dir`` when inside it)."""
    out_dir = Path(out_dir).resolve()
    table = {}
    for o in sorted(plan.objects, key=lambda o: int(o["obj_id"])):
        glb = Path(o["glb_path"]).resolve()
        try:
            glb_rel = str(glb.relative_to(out_dir))
        except ValueError:
            glb_rel = str(glb)
        table[str(int(o["obj_id"]))] = {"base_obj_id": int(o["base_obj_id"]), "catalog_id": o["catalog_id"],
                                        "variant": int(o["variant"]), "kind": o["variant_kind"],
                                        "params": o["variant_params"], "glb": glb_rel}
    return table


def write_dr_dataset(plan: RecipePlan, raw_root: str | Path, out_dir: str | Path, depth_model=None, depth_profile=None,
                     depth_scale_mm: float | None = None, render_failures: list | None = None,
                     progress: Callable[[int, int], None] | None = None) -> dict:
    """Ground truth of the raw frames of a :func:`pipeline.planning.dr.plan_dr` plan, written as
    the BOP dataset (layout in the module docstring; arguments as
    :func:`~pipeline.bop.writer.write_benchmark_dataset`). Returns the report dict
    (``report.json``; ``report.md`` in words), the benchmark writer's plus the extras."""
    out_dir = Path(out_dir)
    written = write_dataset_files(plan, raw_root, out_dir, depth_model=depth_model, depth_profile=depth_profile,
                                  depth_scale_mm=depth_scale_mm, progress=progress)
    split = plan.split
    table = variants_table(plan, out_dir)
    write_json(out_dir / VARIANTS_FILE, table)
    add_variant_fields(out_dir, split, table)
    extras = dr_extras(plan, out_dir, split)
    written.dataset.update(format="bop-scenewise", variants=table, textured_models_dir=TEXTURED_MODELS_DIR,
                           n_novel_objects=dr_metadata(plan).n_objects, **extras)
    write_json(out_dir / schema.DATASET_FILE, written.dataset)
    report = written.report(render_failures)
    markdown = report_markdown(report, "DR fine-tuning").rstrip("\n") + "\n\n" + _extras_markdown(extras)
    report.update(extras)
    write_report(out_dir, report, markdown)
    return report


def dr_extras(plan: RecipePlan, out_dir: Path, split: str) -> dict:
    """What a DR set adds to ``dataset.json`` and the report: ``variant_rejections``,
    ``sources`` (and what was unusable in them), ``placement`` (mode, per-scene physics
    check) and ``target_visibility`` (measured in the written scenes)."""
    md = dr_metadata(plan)
    visibility = target_visibility(out_dir, split)
    # every settle-check entry holds ok, max_penetration_m and stacked; fallback only where taken
    physics = [s for s in md.placement.scenes if s]
    placement_summary = {"mode": md.placement.mode, "scenes_checked": len(physics),
                         "scenes_ok": sum(1 for s in physics if s["ok"]),
                         "scenes_fallback_separated": sum(1 for s in physics if s.get("fallback")),
                         "max_penetration_m": max((s["max_penetration_m"] for s in physics), default=0.0),
                         "objects_stacked": sum(int(s["stacked"]) for s in physics), "scenes": physics}
    return {"variant_rejections": md.variant_rejections,
            "sources": {**md.sources.to_dict(), "texture_problems": md.texture_problems,
                        "distractor_problems": md.distractor_problems},
            "placement": placement_summary, "target_visibility": visibility}


def dr_metadata(plan: RecipePlan) -> DRMetadata:
    """``plan.metadata`` of a DR plan (:class:`InputError` for another kind)."""
    if not isinstance(plan.metadata, DRMetadata):
        raise InputError(f"not a DR plan (protocol {plan.metadata.protocol!r})")
    return plan.metadata


def add_variant_fields(out_dir: str | Path, split: str, table: dict) -> None:
    """Add to every target entry of each scene's sidecar which variant it is
    (``base_obj_id``, ``variant``, ``variant_kind``); files that have them are left
    untouched (resume rewrites nothing)."""
    for path in sorted((Path(out_dir) / split).glob(f"*/{SIDECAR_FILE}")):
        sidecar = read_json(path)
        changed = False
        for entries in sidecar.values():
            for e in entries:
                v = table.get(str(int(e[schema.OBJ_ID])))
                if v is None:
                    continue
                extra = schema.sidecar_variant_fields(v["base_obj_id"], v["variant"], v["kind"])
                if any(e.get(k) != x for k, x in extra.items()):
                    e.update(extra)
                    changed = True
        if changed:
            write_json(path, sidecar)


def _stats(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"n": 0}
    q = np.percentile(v, [10, 25, 50, 75, 90])
    return {"n": int(v.size), "min": float(v.min()), "p10": float(q[0]), "p25": float(q[1]), "median": float(q[2]),
            "p75": float(q[3]), "p90": float(q[4]), "max": float(v.max()), "mean": float(v.mean())}


def target_visibility(out_dir: str | Path, split: str = "train_pbr") -> dict:
    """Distribution of the targets' visibility over the written images, from each
    scene's ``scene_gt_info.json``: ``visib_fract`` and ``px_count_visib`` per target
    instance, the share of targets at least half visible, and per image the smallest
    target ``visib_fract`` and the targets' mean visible pixel area."""
    fracts, pixels, image_min, image_area = [], [], [], []
    for info_path in sorted((Path(out_dir) / split).glob(f"*/{schema.SCENE_GT_INFO_FILE}")):
        for entries in read_json(info_path).values():
            if not entries:
                continue
            f = [schema.visib_fract(e, 0.0) for e in entries]
            p = [float(e[schema.PX_COUNT_VISIB]) for e in entries]  # written by this writer: always there
            fracts += f
            pixels += p
            image_min.append(min(f))
            image_area.append(float(np.mean(p)))
    return {"visib_fract": _stats(fracts), "px_count_visib": _stats(pixels),
            "share_visib_ge_0.5": float(np.mean(np.asarray(fracts) >= 0.5)) if fracts else None,
            "share_visib_ge_0.1": float(np.mean(np.asarray(fracts) >= 0.1)) if fracts else None,
            "per_image_min_visib_fract": _stats(image_min), "per_image_mean_px_count_visib": _stats(image_area)}


def _extras_markdown(extras: dict) -> str:
    lines = [EXTRAS_HEADING]
    vis = extras["target_visibility"]
    for key in ("visib_fract", "px_count_visib", "per_image_min_visib_fract", "per_image_mean_px_count_visib"):
        s = vis[key]
        if s.get("n"):
            lines.append(f"- {key}: median {s['median']:.3g} (p10 {s['p10']:.3g}, p90 {s['p90']:.3g}, "
                         f"min {s['min']:.3g}, max {s['max']:.3g}; n = {s['n']})")
    if vis.get("share_visib_ge_0.5") is not None:
        lines.append(f"- targets at least half visible: {100 * vis['share_visib_ge_0.5']:.1f} %")
    pl = extras["placement"]
    lines += ["", "## Placement", f"- mode: {pl['mode']}"]
    if pl["scenes_checked"]:
        lines.append(f"- physics: {pl['scenes_ok']} of {pl['scenes_checked']} scenes passed the settle check "
                     f"(deepest interpenetration {1000 * pl['max_penetration_m']:.2f} mm, {pl['objects_stacked']} "
                     f"objects resting on others, {pl['scenes_fallback_separated']} scenes fell back to separated)")
    rej = extras["variant_rejections"]
    lines += ["", f"## External variants rejected ({len(rej)})"]
    lines += [f"- {r['catalog_id']}: {r['path']}: {r['reason']}" for r in rej] or ["- none"]
    src = extras["sources"]
    problems = src.get("texture_problems", []) + src.get("distractor_problems", [])
    lines += ["", f"## Unusable texture sets / BOP models ({len(problems)})"]
    lines += [f"- {p['path']}: {p['reason']}" for p in problems] or ["- none"]
    return "\n".join(lines) + "\n"
