"""``poseforge samples``: write the built-in sample objects (GLB) and their ground truth."""
from __future__ import annotations

from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "samples",
        help="write the built-in sample objects (textured GLBs) and samples.json (their true pose, size, symmetry)",
        description=(
            "Generate the built-in sample objects deterministically (no download): one textured GLB per "
            "object (glTF: y up; some stored off-canonical on purpose, e.g. in millimetres or through a "
            "rotated root node) and samples.json with, per object, its category, symmetry label, canonical "
            "size (m), T_true_canonical (stored coordinates -> canonical metres) and file name."
        ),
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..assets.samples import write_samples
    from ..core.errors import InputError

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("output path exists and is not a folder", out)
    index = write_samples(out)
    for name, info in index.items():
        print(f"{name:12s} {info['symmetry']:11s} size {' x '.join(f'{v:.3f}' for v in info['size_m'])} m  {out / info['file']}")
    print(f"wrote {len(index)} samples and {out / 'samples.json'}")
    return 0
