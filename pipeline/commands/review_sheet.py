"""``poseforge review-sheet``: per category, every model's canonical front, side and top views."""
from __future__ import annotations

import argparse
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "review-sheet",
        help="draw each category's models from the front, the side and the top (PNG sheets + index.html)",
        description=(
            "Per category, a PNG sheet with one row per model, least confident first: its canonical front "
            "(from +x), side (from +z) and top (from +y) views with the axes drawn (red +x forward, green +y "
            "up, blue +z), its id, confidence, where its frame comes from (exemplar and residual for aligned "
            "models) and its symmetry label; index.html shows them all in a browser. Ray-cast, no Blender."
        ),
    )
    p.add_argument("--catalog", required=True, metavar="DIR", help="catalog folder")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the sheets (created if missing)")
    p.add_argument("--category", help="only this category")
    p.add_argument("--size", type=int, default=160, metavar="PX", help="view size in pixels (default 160)")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.errors import InputError
    from ..review.sheet import write_review_sheets

    if args.size < 32:
        raise InputError(f"--size must be at least 32 px, not {args.size}")
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr))
    report = write_review_sheets(args.catalog, args.out, category=args.category, size=args.size, progress=progress)
    print(f"poseforge review-sheet: {report.summary()}; open {report.index}")
    return 0
