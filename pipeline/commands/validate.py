"""``poseforge validate DATASET``: check a BOP dataset against its geometry."""
from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "validate",
        help="re-read a BOP dataset and check masks, depth and every file against the models",
        description=(
            "Re-reads DATASET independently of how it was written: ray casts each model at its GT pose with "
            "cam_K and checks the amodal mask (IoU >= 0.98 for objects inside the image), the GT depth on the "
            "visible mask (median error < 1 mm), visib_fract and the pixel counts, and that every JSON field "
            "and file is present and typed right. Exit code 0 when everything passes, 1 otherwise."
        ),
    )
    p.add_argument("dataset", metavar="DATASET", help="dataset folder (holds camera.json, models/, <split>/)")
    p.add_argument("--split", help="check only this split folder (default: all)")
    p.add_argument("--max-images", type=int, metavar="N",
                   help="geometric checks on the first N images of each scene only (JSON is always checked)")
    p.add_argument("--iou-min", type=float, default=0.98, help="minimum amodal mask IoU (default 0.98)")
    p.add_argument("--depth-tol-mm", type=float, default=1.0, help="median depth error bound in mm (default 1)")
    p.add_argument("--json", metavar="FILE", help="also write the full report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..bop.validate import validate_dataset
    from ..core.io_utils import write_json

    rep = validate_dataset(args.dataset, split=args.split, max_images_per_scene=args.max_images,
                           iou_min=args.iou_min, depth_tol_mm=args.depth_tol_mm)
    print(rep.summary())
    if args.json:
        write_json(args.json, rep.to_dict())
    return 0 if rep.ok else 1
