"""``poseforge annotate``: correct a catalog record's frame, scale or symmetry by hand."""
from __future__ import annotations

import argparse

from ..core.errors import InputError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "annotate",
        help="correct a record's canonical frame, scale or symmetry (provenance becomes manual)",
        description=(
            "Rewrite one catalog record and its model files. Directions are named in the record's current "
            "canonical frame (x forward, y up): '--up z' says the object's real up is the current +z axis. "
            "Edits apply in order: --up/--forward, each --rotate, --flip-forward, then the scale; the origin "
            "is re-centred on the bounding-box centre. A later ingest never overwrites a manual edit."
        ),
    )
    p.add_argument("record_id", metavar="ID", help="record id (see catalog.json)")
    p.add_argument("--catalog", required=True, metavar="DIR", help="catalog folder")
    p.add_argument("--up", metavar="DIR", help="the object's up as a current direction: x, -y, +z or 'a,b,c'")
    p.add_argument("--forward", metavar="DIR", help="the object's forward as a current direction")
    p.add_argument("--rotate", action="append", default=[], metavar="AXIS:DEG",
                   help="rotate the object about a canonical axis, e.g. x:90 (repeatable, applied in order)")
    p.add_argument("--flip-forward", action="store_true", help="turn the object 180 degrees about up")
    p.add_argument("--symmetry", metavar="LABEL",
                   help="symmetry in the new frame: none, y-half, y-quarter, y-cone, y-cylinder, box, cube, "
                        "sphere, or per axis like x-half+y-quarter")
    sc = p.add_mutually_exclusive_group()
    sc.add_argument("--scale", type=float, metavar="M_PER_UNIT", help="metres per source unit (0.001: the file is in mm)")
    sc.add_argument("--size", type=float, metavar="M", help="largest canonical extent in metres")
    sc.add_argument("--size-from-category", action="store_true", help="largest extent from the category's size prior")
    p.add_argument("--category", help="set the category")
    p.add_argument("--split", help="set the split (e.g. train, test)")
    p.add_argument("--confirm", action="store_true",
                   help="the canonical frame is right as it is (pose provenance becomes manual)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..assets.edits import annotate_record

    if not any([args.up, args.forward, args.rotate, args.flip_forward, args.symmetry, args.scale, args.size,
                args.size_from_category, args.category, args.split, args.confirm]):
        raise InputError("nothing to change: give --up, --forward, --rotate, --flip-forward, --symmetry, --scale, --size, "
                         "--size-from-category, --category, --split or --confirm")
    # the flags become one similarity delta in the current canonical frame, as the review UI's edits are
    rec = annotate_record(
        args.catalog, args.record_id, up=args.up, forward=args.forward, rotate=args.rotate,
        flip_forward=args.flip_forward, symmetry=args.symmetry, scale=args.scale, size=args.size,
        scale_from_category=args.size_from_category, category=args.category, split=args.split,
        confirm_pose=args.confirm,
    )
    size_mm = ", ".join(f"{v * 1000:.1f}" for v in rec.size)
    print(f"poseforge annotate: {rec.id}: symmetry {rec.symmetry}, size ({size_mm}) mm, scale {rec.scale['factor']:.6g} "
          f"({rec.scale['method']}), provenance {rec.provenance}")
    return 0
