"""The ``poseforge`` command line.

Each subcommand lives in its own module under :mod:`pipeline.commands` and exposes
``add_parser(subparsers)``, which registers the subcommand with ``func`` set to the
function that runs it (``func(args) -> int`` exit code). User-facing failures are
:class:`pipeline.core.errors.PoseforgeError`: printed as one line, exit code 2; so is a
full output disk, wherever the write was.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .core.errors import PoseforgeError, disk_full_error, is_disk_full

#: Subcommand modules, in the order ``--help`` lists them (plan → render → annotate → evaluate).
COMMAND_MODULES = (
    "pipeline.commands.samples",
    "pipeline.commands.ingest",
    "pipeline.commands.annotate",
    "pipeline.commands.align",
    "pipeline.commands.review_sheet",
    "pipeline.commands.render",
    "pipeline.commands.validate",
    "pipeline.commands.predict",
    "pipeline.commands.export",
    "pipeline.commands.import_results",
    "pipeline.commands.eval",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="poseforge",
        description="Synthetic data and evaluation for open-set 6D object pose, size and shape estimation.",
    )
    parser.add_argument("--version", action="version", version=f"poseforge {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except PoseforgeError as e:
        print(f"poseforge {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        if not is_disk_full(e):
            raise
        # a write outside the atomic writers (a library's own file output): same one line
        print(f"poseforge {args.command}: error: {disk_full_error(e.filename or 'an output file')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"poseforge {args.command}: interrupted (finished work is kept; re-run to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
