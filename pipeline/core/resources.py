"""Files poseforge ships beside its code: recipes, sensor profiles, the Blender batch script.

The top-level ``scene_templates/`` and ``configs/`` folders of the repository are the
source; a wheel carries copies of them as package data under ``pipeline/_data/`` (the
build step in ``setup.py`` copies them at build time). :func:`data_file` resolves a
relative path such as ``"scene_templates/benchmark.yaml"`` through
:mod:`importlib.resources`, so an installed package never looks for a source tree; only
a source checkout (editable install, ``python -m pipeline`` from the repo), which has no
``_data`` copy, falls back to the folders next to the package.

``blender_addon`` is installed as a package beside ``pipeline``; :func:`batch_script`
finds its ``batch.py`` (the script every Blender worker runs) through the import system
without importing ``blender_addon`` itself (which needs bpy).
"""
from __future__ import annotations

import importlib.resources
import importlib.util
from pathlib import Path

from .errors import InputError

#: Package-relative folder of the shipped data in a wheel.
DATA_PACKAGE_DIR = "_data"
#: Top-level folders shipped as package data (the build step copies exactly these).
DATA_DIRS = ("scene_templates", "configs")


def _package_root() -> Path:
    return Path(str(importlib.resources.files("pipeline")))


def import_root() -> Path:
    """The folder holding the ``pipeline`` package (``site-packages`` once installed,
    the repository in a source checkout): what a worker puts on ``sys.path``."""
    return _package_root().parent


def data_file(relpath: str) -> Path:
    """Path of a shipped file, e.g. ``data_file("scene_templates/benchmark.yaml")``.

    ``relpath``: POSIX path relative to the repository root, starting with one of
    :data:`DATA_DIRS`. Raises :class:`InputError` (naming the path) if it is not shipped.
    """
    top = relpath.split("/", 1)[0]
    if top not in DATA_DIRS:
        raise InputError(f"not a shipped data folder: {top!r} (known: {', '.join(DATA_DIRS)})", relpath)
    shipped = importlib.resources.files("pipeline").joinpath(DATA_PACKAGE_DIR, *relpath.split("/"))
    if shipped.is_file():
        return Path(str(shipped))
    source = import_root() / relpath  # a source checkout: the folders themselves
    if source.is_file():
        return source
    raise InputError("shipped file not found (neither in the installed package nor a source checkout)", relpath)


def batch_script() -> Path:
    """``blender_addon/batch.py`` of the installed (or source) ``blender_addon`` package."""
    spec = importlib.util.find_spec("blender_addon")
    if spec is None or not spec.submodule_search_locations:
        raise InputError("the blender_addon package is not installed beside pipeline", "blender_addon/batch.py")
    path = Path(next(iter(spec.submodule_search_locations))) / "batch.py"
    if not path.is_file():
        raise InputError("Blender batch script missing from the installed package", path)
    return path
