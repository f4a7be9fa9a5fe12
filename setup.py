"""Build step of the poseforge package (everything else is in ``pyproject.toml``).

``scene_templates/`` and ``configs/`` stay top-level folders in the repository (the
source); a wheel ships copies as package data under ``pipeline/_data/``, where
:func:`pipeline.core.resources.data_file` finds them with ``importlib.resources``. An editable
install needs no copy: there ``data_file`` reads the folders themselves.
"""
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
DATA_DIRS = ("scene_templates", "configs")  # = pipeline.core.resources.DATA_DIRS
DATA_SUFFIXES = (".yaml", ".yml", ".json")


class BuildPyWithData(build_py):
    """``build_py`` that also copies the shipped data folders into ``pipeline/_data``."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # the editable package reads the source folders directly
        for name in DATA_DIRS:
            if not (ROOT / name).is_dir():  # e.g. an sdist built without MANIFEST.in
                raise FileNotFoundError(f"{ROOT / name}: data folder missing; the wheel would ship without it")
            for src in sorted((ROOT / name).rglob("*")):
                if src.is_file() and src.suffix in DATA_SUFFIXES:
                    dst = Path(self.build_lib) / "pipeline" / "_data" / src.relative_to(ROOT)
                    self.mkpath(str(dst.parent))
                    self.copy_file(str(src), str(dst))


if __name__ == "__main__":  # setuptools' build backend runs this file as __main__ too
    setup(cmdclass={"build_py": BuildPyWithData})
