"""Build the installable Blender extension zip of poseforge (the review UI).

    python -m blender_addon.build_extension --out build/addon [--blender BLENDER]
        [--bundle-binary-deps] [--wheel WHEEL ...]

What goes into the zip (``poseforge-<version>.zip``, manifest at its root, as Blender's
``extension build`` lays it out):

* this package's modules (``__init__.py``, ``ui/``, ``catalog_import.py`` ...; not this
  builder), imported relatively as extensions require;
* ``wheels/poseforge-<version>-py3-none-any.whl`` — the ``pipeline`` package, built here
  from the source tree. The UI calls the same ``pipeline`` code as the CLI (``review``,
  ``assets.edits.apply_edit``, ``planning.cameras``); Blender installs extension
  wheels into its extension site-packages, so ``import pipeline`` works in the installed
  extension exactly as in the source tree;
* pure-Python dependencies (:data:`PURE_DEPENDENCIES`: trimesh) repacked as wheels from this
  Python environment, so the build needs no network;
* with ``--bundle-binary-deps``: the compiled dependencies (:data:`BINARY_DEPENDENCIES`:
  scipy for the convex hull and k-d trees, pillow for textures) repacked from this
  environment too. They only run on this platform and Python (Blender 4.2–5.0 ship Python
  3.11), so the manifest then says ``platforms = [...]`` and the zip name carries it.
  Without them the installed extension browses, filters and edits, but *save* and
  *propose* need scipy and pillow importable in Blender's Python (``--wheel`` adds wheels
  you downloaded for your platform, e.g. ``pip download scipy pillow --only-binary=:all:
  --python-version 3.11 --platform win_amd64 -d wheels``). numpy is Blender's own.

The staged folder is built by ``blender --command extension build`` and the zip checked by
``extension validate`` when a Blender binary is available (``--blender`` or ``blender`` on
``PATH``); else by the same tool, ``blender_ext.py``, which the bpy wheel ships and which
runs under plain Python; only without either is the zip written here with the same layout.
In every case the manifest is first checked by :func:`validate_manifest`.
"""
from __future__ import annotations

import argparse
import base64
import csv
import hashlib
import importlib.metadata
import io
import os
import platform
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Iterable
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib  # type: ignore

from .batch import MIN_BLENDER_VERSION

ADDON_DIR = Path(__file__).resolve().parent
REPO = ADDON_DIR.parent
PURE_DEPENDENCIES = ("trimesh",)
BINARY_DEPENDENCIES = ("scipy", "pillow")
#: Files of this package that stay out of the extension.
EXCLUDE = {"build_extension.py"}
#: Fixed zip timestamp: the same sources give the same bytes.
ZIP_DATE = (2024, 1, 1, 0, 0, 0)
PLATFORMS = ("windows-x64", "windows-arm64", "macos-x64", "macos-arm64", "linux-x64")
PERMISSIONS = ("files", "network", "clipboard", "camera", "microphone")
REQUIRED = ("schema_version", "id", "version", "name", "tagline", "maintainer", "type", "blender_version_min", "license")


# --- manifest checks ------------------------------------------------------------------
def _version_tuple(text: str) -> tuple | None:
    m = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)", str(text))
    return tuple(int(v) for v in m.groups()) if m else None


def validate_manifest(manifest: dict, base_dir: str | os.PathLike) -> list[str]:
    """Problems of a ``blender_manifest.toml`` (parsed), one line each; ``[]`` when valid.

    ``base_dir``: the folder the manifest sits in (``wheels`` paths are relative to it).
    Checks the rules Blender's ``extension validate`` applies to schema 1.0.0: required
    keys, ``id`` an identifier, semantic versions, a tagline of at most 64 characters not
    ending in punctuation, ``type``, SPDX licences, permissions with reasons, wheels that
    exist, known platforms.
    """
    problems = [f"missing required key {k!r}" for k in REQUIRED if k not in manifest]
    if manifest.get("schema_version", "1.0.0") != "1.0.0":
        problems.append(f"schema_version {manifest['schema_version']!r}: only 1.0.0 is known")
    if "id" in manifest and not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", str(manifest["id"])):
        problems.append(f"id {manifest['id']!r} must be a Python identifier (letters, digits, underscores)")
    if "version" in manifest and _version_tuple(manifest["version"]) is None:
        problems.append(f"version {manifest['version']!r} is not a semantic version X.Y.Z")
    tagline = str(manifest.get("tagline", "x"))
    if len(tagline) > 64 or not tagline or tagline[-1] in ".,;:!?":
        problems.append(f"tagline {tagline!r} must be 1-64 characters, not ending in punctuation")
    if "type" in manifest and manifest["type"] not in ("add-on", "theme"):
        problems.append(f"type {manifest['type']!r} must be 'add-on' or 'theme'")
    vmin = _version_tuple(manifest.get("blender_version_min", "4.2.0"))
    if vmin is None or vmin < (4, 2, 0):
        problems.append(f"blender_version_min {manifest.get('blender_version_min')!r} must be X.Y.Z >= 4.2.0")
    licenses = manifest.get("license", ["SPDX:x"])
    if not isinstance(licenses, list) or not licenses or not all(str(v).startswith("SPDX:") for v in licenses):
        problems.append("license must be a non-empty list of 'SPDX:...' identifiers")
    for key, reason in (manifest.get("permissions") or {}).items():
        if key not in PERMISSIONS:
            problems.append(f"unknown permission {key!r} (known: {', '.join(PERMISSIONS)})")
        elif not isinstance(reason, str) or not reason or len(reason) > 64 or reason[-1] in ".,;:!?":
            problems.append(f"permission {key!r}: the reason must be 1-64 characters, not ending in punctuation")
    for wheel in manifest.get("wheels", []) or []:
        if not str(wheel).startswith("./") or not str(wheel).endswith(".whl"):
            problems.append(f"wheel {wheel!r} must be a './'-relative path to a .whl")
        elif not (Path(base_dir) / wheel).is_file():
            problems.append(f"wheel {wheel!r} not found next to the manifest")
    for plat in manifest.get("platforms", []) or []:
        if plat not in PLATFORMS:
            problems.append(f"unknown platform {plat!r} (known: {', '.join(PLATFORMS)})")
    return problems


# --- wheels ---------------------------------------------------------------------------
def _record_line(name: str, data: bytes) -> list:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return [name, f"sha256={digest}", str(len(data))]


def _write_wheel(path: Path, files: dict, dist_info: str) -> Path:
    """A wheel at ``path`` from ``{arcname: bytes}``; RECORD is computed and added."""
    rows = [_record_line(n, d) for n, d in sorted(files.items())] + [[f"{dist_info}/RECORD", "", ""]]
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    files = dict(files)
    files[f"{dist_info}/RECORD"] = buf.getvalue().encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, files[name])
    return path


def _source_files(root: Path, rel_to: Path, suffixes=(".py", ".yaml", ".json", ".toml")) -> dict:
    return {p.relative_to(rel_to).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.suffix in suffixes and "__pycache__" not in p.parts}


def build_pipeline_wheel(out_dir: Path) -> Path:
    """``poseforge-<version>-py3-none-any.whl`` holding the ``pipeline`` package."""
    version = _project_version()
    dist_info = f"poseforge-{version}.dist-info"
    files = _source_files(REPO / "pipeline", REPO)
    # Recipes and sensor profiles ship inside the package, where pipeline.core.resources looks
    # (as setup.py's build step lays them out for `pip wheel .`).
    for folder in ("scene_templates", "configs"):  # = pipeline.core.resources.DATA_DIRS
        files.update({f"pipeline/_data/{rel}": data for rel, data in _source_files(REPO / folder, REPO).items()})
    files[f"{dist_info}/METADATA"] = (
        f"Metadata-Version: 2.1\nName: poseforge\nVersion: {version}\n"
        "Summary: poseforge pipeline (bundled with the poseforge Blender extension)\n"
        "License: Apache-2.0\nRequires-Python: >=3.11\n").encode()
    files[f"{dist_info}/WHEEL"] = b"Wheel-Version: 1.0\nGenerator: poseforge build_extension\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
    files[f"{dist_info}/top_level.txt"] = b"pipeline\n"
    return _write_wheel(out_dir / f"poseforge-{version}-py3-none-any.whl", files, dist_info)


def repack_installed(name: str, out_dir: Path) -> Path:
    """Wheel of an installed distribution ``name``, rebuilt from its installed files
    (no network). Its tag is the one the installer recorded (``py3-none-any`` for pure
    packages; a platform tag for compiled ones)."""
    dist = importlib.metadata.distribution(name)
    wheel_meta = dist.read_text("WHEEL") or ""
    tags = [line.split(":", 1)[1].strip() for line in wheel_meta.splitlines() if line.startswith("Tag:")]
    if not tags:
        raise RuntimeError(f"{name}: installed without wheel metadata; cannot repack it")
    site = Path(dist.locate_file(""))
    files = {}
    for f in dist.files or []:
        rel = f.as_posix()
        if rel.startswith("..") or "__pycache__" in rel or rel.endswith(".pyc") or rel.endswith("/RECORD") \
                or rel.endswith("INSTALLER") or rel.endswith("direct_url.json") or rel.endswith("REQUESTED"):
            continue
        src = site / rel
        if src.is_file():
            files[rel] = src.read_bytes()
    dist_name = re.sub(r"[-_.]+", "_", dist.metadata["Name"])
    dist_info = next(n.split("/")[0] for n in files if n.split("/")[0].endswith(".dist-info"))
    # one tag per wheel file name: the first recorded (compressed tag sets are not needed)
    path = out_dir / f"{dist_name}-{dist.version}-{tags[0]}.whl"
    return _write_wheel(path, files, dist_info)


def _project_version() -> str:
    text = (REPO / "pyproject.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)["project"]["version"]


def current_platform() -> str:
    machine = platform.machine().lower()
    arch = "arm64" if machine in ("arm64", "aarch64") else "x64"
    system = {"linux": "linux", "darwin": "macos", "win32": "windows"}.get(sys.platform, sys.platform)
    return f"{system}-{arch}"


# --- staging and zipping ------------------------------------------------------------------
def stage(stage_dir: Path, wheels: Iterable[Path], platforms: list | None = None) -> Path:
    """Copy the extension's files into ``stage_dir`` and write its manifest with
    ``wheels`` (and ``platforms``) added."""
    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    for rel, data in _source_files(ADDON_DIR, ADDON_DIR, suffixes=(".py",)).items():
        if rel in EXCLUDE:
            continue
        (stage_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        (stage_dir / rel).write_bytes(data)
    wheel_dir = stage_dir / "wheels"
    wheel_dir.mkdir(parents=True, exist_ok=True)
    names = []
    for w in wheels:
        shutil.copyfile(w, wheel_dir / Path(w).name)
        names.append(f"./wheels/{Path(w).name}")
    text = (ADDON_DIR / "blender_manifest.toml").read_text(encoding="utf-8")
    extra = "wheels = [\n" + "".join(f'  "{n}",\n' for n in sorted(names)) + "]\n"
    if platforms:
        extra += "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]\n"
    # top-level keys must precede the first [table]
    head, sep, tail = text.partition("\n[")
    manifest_text = head.rstrip("\n") + "\n" + extra + ("\n[" + tail if sep else "")
    (stage_dir / "blender_manifest.toml").write_text(manifest_text, encoding="utf-8")
    return stage_dir


def zip_folder(folder: Path, path: Path) -> Path:
    """Deterministic zip of ``folder``'s contents at the archive root, written atomically."""
    tmp = path.with_name(f".{path.name}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(folder.rglob("*")):
            if p.is_file():
                info = zipfile.ZipInfo(p.relative_to(folder).as_posix(), ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                z.writestr(info, p.read_bytes())
    os.replace(tmp, path)
    return path


def blender_version(binary: str) -> tuple[int, ...] | None:
    """``(major, minor[, patch])`` that ``binary --version`` prints, or ``None``."""
    try:
        run = subprocess.run([binary, "--version"], capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return None
    found = re.search(r"^Blender (\d+)\.(\d+)(?:\.(\d+))?", run.stdout, re.MULTILINE)
    return tuple(int(g) for g in found.groups() if g is not None) if found else None


def find_blender(explicit: str | None = None) -> str | None:
    """``explicit``, else a ``blender`` on ``PATH`` new enough to build extensions (an
    older one, e.g. Debian 12's 3.4.1, has no ``--command extension``: the bpy wheel's
    tool builds instead)."""
    if explicit:
        return explicit
    found = shutil.which("blender")
    version = blender_version(found) if found else None
    return found if version is not None and version >= MIN_BLENDER_VERSION else None


def blender_ext_script() -> Path | None:
    """Blender's own extension tool (``blender_ext.py``, what ``blender --command
    extension`` runs) as shipped in the installed ``bpy`` wheel; it runs under plain
    Python. ``None`` without the wheel. Found without importing ``bpy``."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    for root in (spec.submodule_search_locations or []) if spec else []:
        found = sorted(Path(root).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if found:
            return found[-1]
    return None


def _run(cmd: list, what: str) -> None:
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"{what} failed: {(run.stderr.strip() or run.stdout.strip())[-2000:]}")


def build(out_dir: str | os.PathLike, blender: str | None = "auto", bundle_binary: bool = False,
          extra_wheels: Iterable[str] = ()) -> dict:
    """Build the extension zip into ``out_dir``; returns ``{"zip", "stage", "method",
    "wheels", "manifest"}``. ``blender``: a binary, ``"auto"`` (``PATH``) or ``None``
    (always the Python builder). Raises ``RuntimeError`` for an invalid manifest or a
    failed Blender build."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    wheel_tmp = out / "wheels-build"
    shutil.rmtree(wheel_tmp, ignore_errors=True)
    wheels = [build_pipeline_wheel(wheel_tmp)] + [repack_installed(n, wheel_tmp) for n in PURE_DEPENDENCIES]
    platforms = None
    if bundle_binary:
        wheels += [repack_installed(n, wheel_tmp) for n in BINARY_DEPENDENCIES]
        platforms = [current_platform()]
    wheels += [Path(w) for w in extra_wheels]
    stage_dir = stage(out / "stage" / "poseforge", wheels, platforms)
    manifest = tomllib.loads((stage_dir / "blender_manifest.toml").read_text(encoding="utf-8"))
    problems = validate_manifest(manifest, stage_dir)
    if problems:
        raise RuntimeError("invalid blender_manifest.toml: " + "; ".join(problems))
    name = f"{manifest['id']}-{manifest['version']}" + (f"-{platforms[0].replace('-', '_')}" if platforms else "") + ".zip"
    binary = find_blender(None if blender == "auto" else blender) if blender else None
    script = blender_ext_script() if blender else None
    target = out / name
    if binary:
        tool, method = [binary, "--factory-startup", "--command", "extension"], "blender"
    elif script:
        tool, method = [sys.executable, str(script)], "blender_ext (bpy wheel)"
    if binary or script:
        _run(tool + ["build", "--source-dir", str(stage_dir), "--output-filepath", str(target)], f"{method} build")
        _run(tool + ["validate", str(target)], f"{method} validate")
    else:
        zip_folder(stage_dir, target)
        method = "python"
    shutil.rmtree(wheel_tmp, ignore_errors=True)
    return {"zip": str(out / name), "stage": str(stage_dir), "method": method,
            "wheels": [Path(w).name for w in wheels], "manifest": manifest}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m blender_addon.build_extension",
                                     description="Build the installable poseforge Blender extension zip.")
    parser.add_argument("--out", default="build/addon", help="output folder (default build/addon)")
    parser.add_argument("--blender", help="Blender binary for `blender --command extension build` (default: blender on PATH)")
    parser.add_argument("--python-only", action="store_true", help="build the zip in Python even if Blender is available")
    parser.add_argument("--bundle-binary-deps", action="store_true",
                        help=f"also repack {', '.join(BINARY_DEPENDENCIES)} from this environment (platform-specific zip)")
    parser.add_argument("--wheel", action="append", default=[], help="extra wheel to bundle (repeatable)")
    args = parser.parse_args(argv)
    try:
        result = build(args.out, blender=None if args.python_only else (args.blender or "auto"),
                       bundle_binary=args.bundle_binary_deps, extra_wheels=args.wheel)
    except (RuntimeError, OSError, importlib.metadata.PackageNotFoundError) as e:
        print(f"build_extension: error: {e}", file=sys.stderr)
        return 1
    print(f"{result['zip']} (built by {result['method']}; wheels: {', '.join(result['wheels'])})")
    print(f"install: Blender › Edit › Preferences › Get Extensions › ⌄ › Install from Disk… › {result['zip']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
