"""``poseforge export``: write a dataset in the layout a published method reads.

::

    poseforge export foundationpose DATASET OUT [--per frame|scene] [--depth-dir depth] [--split S]
    poseforge export bop-method --method sam6d|gigapose|megapose DATASET OUT [--name tudl] [--copy]
    poseforge export omni6dpose DATASET OUT        # GenPose++ / Omni6DPose toolkit frames

The method then runs unchanged in its own environment; ``poseforge import`` (or
``poseforge eval`` for BOP CSV) brings its results back. See :mod:`pipeline.bridges`.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from ..api.bridges import ExportReport, export


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="write a dataset in the layout FoundationPose, SAM-6D, GigaPose, MegaPose or GenPose++ reads",
        description=__doc__.split("::")[0].strip(),
    )
    sub = p.add_subparsers(dest="bridge", metavar="METHOD", required=True)

    fp = sub.add_parser(
        "foundationpose", help="FoundationPose demo folders (rgb/, depth/ mm, masks/, cam_K.txt, mesh/ in metres)",
        description="One FoundationPose demo folder per GT instance and image (--per frame: the demo registers each "
                    "view) or per scene and object (--per scene: it registers the first image and tracks the rest), "
                    "a metre-scaled mesh per object, run_foundationpose.sh (run_demo.py on every folder, from the "
                    "FoundationPose checkout) and a manifest for 'poseforge import foundationpose'.",
    )
    _dataset_args(fp)
    fp.add_argument("--per", choices=("frame", "scene"), default="frame",
                    help="one folder per instance and image (default) or per scene and object")
    fp.add_argument("--mask-dir", default="mask_visib", help="instance masks handed to the method (default mask_visib)")
    fp.add_argument("--copy-meshes", action="store_true", help="copy the mesh into every folder instead of a symlink")
    fp.set_defaults(func=run_foundationpose)

    bm = sub.add_parser(
        "bop-method", help="a BOP dataset under the name and folders SAM-6D / GigaPose / MegaPose read",
        description="Links (or copies) the BOP entries of DATASET under OUT/<name>/ with the model folders, split "
                    "folder, camera.json and test_targets_bop19.json the method reads, ground-truth detections in "
                    "CNOS format where it reads them (without those its loader would drop, which are listed), and "
                    "OUT/HOWTO_<method>.txt with the steps to run it.",
    )
    bm.add_argument("--method", required=True, choices=("sam6d", "gigapose", "megapose"))
    _dataset_args(bm)
    bm.add_argument("--name", default=None,
                    help="BOP dataset name to export under (the methods find datasets by name; default tudl)")
    bm.add_argument("--copy", action="store_true", help="copy files instead of relative symlinks (to move the export)")
    bm.set_defaults(func=run_bop_method)

    om = sub.add_parser(
        "omni6dpose", help="Omni6DPose frames (<im>_color.png, _depth.exr m, _mask.exr, _meta.json) for GenPose++",
        description="Writes OUT/<scene>/<im>_{color.png,depth.exr,mask.exr,meta.json} and OUT/obj_meta.json (GenPose2 "
                    "reads it as configs/real_obj_meta.json); results come back with 'poseforge import genpose'.",
    )
    _dataset_args(om)
    om.add_argument("--mask-dir", default="mask_visib", help="instance masks written to _mask.exr (default mask_visib)")
    om.set_defaults(func=run_omni6dpose)


def _dataset_args(p) -> None:
    p.add_argument("dataset", metavar="DATASET", help="poseforge / BOP dataset folder")
    p.add_argument("out", metavar="OUT", help="output folder")
    p.add_argument("--split", default=None, help="split folder (default: test, or the only one)")
    p.add_argument("--depth-dir", default="depth", help="depth handed to the method: depth (sensor, default) or depth_gt")


def _report(report: ExportReport, last_line: str | None = None) -> int:
    """Print an export's notes and problems (stderr), then ``last_line``; exit code 1
    when anything was left out."""
    for note in report.notes:
        print(f"  note: {note}")
    for problem in report.problems:
        print(f"poseforge export: error: {problem}", file=sys.stderr)
    if last_line:
        print(last_line)
    return 0 if report.complete else 1


def _print_skipped(skipped: list[dict[str, Any]], limit: int = 20) -> None:
    """One line per skipped instance or image of an export manifest (the first ``limit``)."""
    for s in skipped[:limit]:
        inst = f" instance {s['inst']}" if "inst" in s else ""
        print(f"  not exported: scene {s['scene_id']} image {s['im_id']}{inst}: {s['reason']} (scored as a failure)")
    if len(skipped) > limit:
        print(f"  ... and {len(skipped) - limit} more (listed under 'skipped' in the manifest)")


def run_foundationpose(args: argparse.Namespace) -> int:
    from ..bridges.foundationpose import MANIFEST, RUN_SCRIPT

    rep = export("foundationpose", args.dataset, args.out, split=args.split, depth_dir=args.depth_dir, per=args.per,
                 mask_dir=args.mask_dir, copy_meshes=args.copy_meshes)
    m = rep.manifest
    n_frames = sum(len(f["frames"]) for f in m["folders"])
    print(f"wrote {len(m['folders'])} FoundationPose folders ({n_frames} frames) to {args.out}/; "
          f"run {RUN_SCRIPT} from the FoundationPose checkout, then 'poseforge import foundationpose {args.out} ...'")
    _print_skipped(m["skipped"])
    return _report(rep, f"manifest: {args.out}/{MANIFEST}")


def run_bop_method(args: argparse.Namespace) -> int:
    rep = export("bop-method", args.dataset, args.out, split=args.split, depth_dir=args.depth_dir, method=args.method,
                 name=args.name, copy=args.copy)
    m = rep.manifest
    dets = "".join(f" and {args.out}/{rel}" for rel in m["detections"])
    print(f"wrote {args.out}/{m['name']}/ for {args.method} (layout of {m['checked_against']}){dets}")
    _print_skipped(m["skipped"])
    return _report(rep, f"next steps: {args.out}/HOWTO_{args.method}.txt")


def run_omni6dpose(args: argparse.Namespace) -> int:
    rep = export("omni6dpose", args.dataset, args.out, split=args.split, depth_dir=args.depth_dir,
                 mask_dir=args.mask_dir)
    m = rep.manifest
    print(f"wrote {m['n_frames']} Omni6DPose frames to {args.out}/ and {args.out}/obj_meta.json "
          f"({len(m['classes'])} classes); GenPose++'s detect_match.pkl comes back with 'poseforge import genpose'")
    return _report(rep)
