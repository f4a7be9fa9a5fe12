"""``poseforge align``: unreviewed models take the frame of their category's reviewed exemplar."""
from __future__ import annotations

import argparse
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "align",
        help="give unreviewed models the canonical frame and symmetry of their category's reviewed exemplar",
        description=(
            "For every record whose category has reviewed members (pose provenance manual: set with "
            "`poseforge annotate` or the review UI), register its canonical model onto each of them (24 axis "
            "starts, ICP with a bounded per-axis stretch, symmetric Chamfer cost) and give it the up, forward "
            "and symmetry label of the nearest one: provenance 'aligned', with the exemplar id, the residual "
            "and a confidence (low confidence adds a warning). Records a person set or confirmed are never "
            "touched; records aligned before are kept while their category's exemplars are unchanged "
            "(--force aligns them again). Exit code 0 unless --strict and a record failed."
        ),
    )
    p.add_argument("--catalog", required=True, metavar="DIR", help="catalog folder")
    p.add_argument("--category", help="only this category")
    p.add_argument("--ids", nargs="+", metavar="ID", help="only these records")
    p.add_argument("--force", action="store_true", help="align again records aligned under the same exemplars")
    p.add_argument("--strict", action="store_true", help="exit code 1 when any record failed")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..assets.align import align_catalog

    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr))
    report = align_catalog(args.catalog, category=args.category, ids=args.ids, force=args.force, progress=progress)
    print(f"poseforge align: {report.summary()}; catalog {args.catalog}")
    return 1 if (args.strict and report.count("failed")) else 0
