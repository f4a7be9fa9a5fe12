"""``poseforge ingest``: mesh files or a local Objaverse cache → a canonical asset catalog."""
from __future__ import annotations

import argparse
import os
import sys

from ..api.ingest import IngestConfig, ObjaverseSource
from ..core.errors import InputError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "ingest",
        help="canonicalize mesh files (or a local Objaverse cache) into an asset catalog",
        description=(
            "Load each model (GLB/glTF, OBJ+MTL, PLY, STL; FBX, USD, Alembic, .blend and Draco glTF "
            "through Blender), propose its canonical frame (forward +x, up +y, origin at the bounding-box "
            "centre), symmetry and metric scale, and write models/<id>/model.glb (m) and model.ply (mm), "
            "catalog.json, models_info.json (BOP) and failures.json. Re-running reuses finished records "
            "(by sha256); manual edits are never overwritten. Exit code 0 unless --strict and a file failed."
        ),
    )
    p.add_argument("sources", nargs="*", metavar="SRC", help="mesh files or folders (searched recursively)")
    p.add_argument("--catalog", required=True, metavar="DIR", help="catalog folder (created if missing)")
    obj = p.add_argument_group("Objaverse cache")
    obj.add_argument("--objaverse-root", metavar="DIR", help="local cache: object-paths.json.gz + glbs/XXX-YYY/<uid>.glb")
    obj.add_argument("--lvis", metavar="FILE", help="LVIS-style {category: [uid, ...]} (.json or .json.gz): categories and filter")
    obj.add_argument("--lgm", metavar="FILE", help="LGM-style csv of 'dir_id,uid' rows: keep only these uids")
    obj.add_argument("--min-per-category", type=int, default=None, metavar="N",
                     help="drop categories with fewer objects (with --lvis; default 15, as ObjaversePose)")
    obj.add_argument("--test-categories", metavar="N|LIST",
                     help="held-out split by category: a number N (deterministic choice) or a comma list; "
                          "their objects get split 'test', the others 'train'")
    obj.add_argument("--split-seed", default="poseforge", help="seed of the held-out category choice")
    obj.add_argument("--limit", type=int, metavar="N", help="ingest only the first N selected objects (by uid)")
    p.add_argument("--category", help="category of every SRC model (enables the size prior)")
    p.add_argument("--categories", metavar="FILE",
                   help="categories by file stem: JSON {stem: category} (samples.json works) or CSV stem,category; "
                        "per-source up axes as {stem: {\"category\": ..., \"source_up\": \"z\"}} or a third CSV "
                        "column (overrides --source-up for that source)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="parallel worker processes (default: the number of cores)")
    p.add_argument("--face-budget", type=int, default=None, metavar="N",
                   help="faces above which a model is decimated or rejected (default 500000)")
    p.add_argument("--on-large", choices=("decimate", "reject"), default=None,
                   help="above the face budget: decimate (quadric edge collapse per part, UV textures kept) or reject")
    p.add_argument("--blender", metavar="PATH", help="Blender binary for FBX/Draco (default: the bpy wheel of this Python)")
    p.add_argument("--symmetry-tol", type=float, default=None,
                   help="symmetry tolerance: mean surface distance relative to the diameter (default 0.01)")
    p.add_argument("--no-colors", action="store_true", help="ignore textures/colours when testing symmetries")
    p.add_argument("--source-up", choices=("y", "z", "auto"), default=None,
                   help="up axis of these sources: y or z (the file's coordinates; overrides the format), or auto "
                        "(stability decides, also for glTF known to be mis-authored). Default: the format's own "
                        "declaration (glTF/GLB +y, FBX/USD/Alembic/.blend as Blender imports them); OBJ/STL/PLY/OFF "
                        "declare nothing, so auto. A declared up wins when the model can stand on it")
    p.add_argument("--orient-cmd", metavar="CMD",
                   help="external orientation proposer run in its own environment (e.g. an Orient-Anything-style "
                        "network): one long-lived process, one JSON line per model in, one out (README: ingest)")
    p.add_argument("--orient-timeout", type=float, default=None, metavar="S",
                   help="seconds --orient-cmd may take per model (default 600)")
    sc = p.add_mutually_exclusive_group()
    sc.add_argument("--scale", type=float, metavar="M_PER_UNIT", help="manual scale for every model (e.g. 0.001 for mm files)")
    sc.add_argument("--size", type=float, metavar="M", help="manual largest extent (m) for every model")
    p.add_argument("--align", action="store_true",
                   help="then give these models the frame of their category's reviewed exemplar, where one exists "
                        "(poseforge align on the ingested records)")
    p.add_argument("--strict", action="store_true", help="exit code 1 when any file failed")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary")
    p.set_defaults(func=run)


def ingest_config(args: argparse.Namespace) -> IngestConfig:
    """The flags as an :class:`~pipeline.api.IngestConfig` (per-model options that are
    not given keep :class:`~pipeline.assets.ingest.IngestOptions`' defaults)."""
    from ..assets.ingest import IngestOptions

    given = {"face_budget": args.face_budget, "on_large": args.on_large, "blender": args.blender,
             "symmetry_tol": args.symmetry_tol, "use_colors": False if args.no_colors else None,
             "scale_factor": args.scale, "size_m": args.size, "source_up": args.source_up,
             "orient_cmd": args.orient_cmd, "orient_timeout_s": args.orient_timeout}
    objaverse = None
    if args.objaverse_root:
        objaverse = ObjaverseSource(args.objaverse_root, lvis=args.lvis, lgm=args.lgm,
                                    min_per_category=args.min_per_category, test_categories=args.test_categories,
                                    split_seed=args.split_seed, limit=args.limit)
    elif args.lvis or args.lgm or args.test_categories:
        raise InputError("--lvis, --lgm and --test-categories need --objaverse-root")
    return IngestConfig(category=args.category, categories=args.categories, objaverse=objaverse,
                        options=IngestOptions(**{k: v for k, v in given.items() if v is not None}),
                        workers=args.workers, align=args.align)


def run(args: argparse.Namespace) -> int:
    from ..api.ingest import ingest

    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr))
    result = ingest(args.sources, args.catalog, ingest_config(args), progress=progress)
    report = result.report
    print(f"poseforge ingest: {report.summary()}; catalog {args.catalog}")
    if report.failures:
        print(f"poseforge ingest: {len(report.failures)} failure(s) listed in {os.path.join(args.catalog, 'failures.json')}",
              file=sys.stderr)
    if result.aligned is not None:
        print(f"poseforge ingest --align: {result.aligned.summary()}")
    return 1 if (args.strict and result.failed) else 0
