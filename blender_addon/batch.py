"""Entry script for Blender batch jobs.

Runs the same way under the bpy wheel and a Blender binary::

    python blender_addon/batch.py JOB [ARGS...]
    blender -b --factory-startup -P blender_addon/batch.py -- JOB [ARGS...]

``JOB`` names a module of this package (see :data:`JOBS`) whose ``main(argv) -> int``
does the work. A Blender older than :data:`MIN_BLENDER_VERSION` prints one line and exits 3
before any job starts. Any exception prints one line plus a traceback on stderr and exits 1:
Blender itself would exit 0 after a script error, so the exit code is forced here.
"""
import importlib
import os
import sys
import traceback

#: job name → module of blender_addon with ``main(argv) -> int``
JOBS = {
    "worker": "blender_addon.worker",        # persistent scene-spec render worker
    "convert": "blender_addon.convert",      # any Blender-readable mesh → GLB
    "load-model": "blender_addon.catalog_import",  # load a catalog model (checks, dumps)
    "physics": "blender_addon.physics",      # drop objects onto a floor (rigid bodies), settled poses
}


#: The oldest Blender whose Python API the jobs use (5.0 is what they are tested on).
MIN_BLENDER_VERSION = (4, 2, 0)


def _version_problem():
    """One line when this Blender is older than :data:`MIN_BLENDER_VERSION`, else None
    (checked first: an old Blender would otherwise fail deep inside a job)."""
    import bpy

    if tuple(bpy.app.version) < MIN_BLENDER_VERSION:
        need = ".".join(str(v) for v in MIN_BLENDER_VERSION[:2])
        where = getattr(bpy.app, "binary_path", "") or sys.executable
        return f"needs Blender >= {need}, found {bpy.app.version_string} ({where})"
    return None


def _script_args(argv):
    """Arguments after ``--`` under Blender; everything after the script under Python."""
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    return argv[1:]


def main(argv=None) -> int:
    args = _script_args(sys.argv if argv is None else argv)
    if not args or args[0] not in JOBS:
        print(f"usage: batch.py JOB [ARGS...] with JOB one of: {', '.join(sorted(JOBS))}", file=sys.stderr)
        return 2
    problem = _version_problem()
    if problem:
        print(f"poseforge batch: error: {problem}", file=sys.stderr)
        return 3  # = pipeline.core.blender_jobs.EXIT_UNSUPPORTED_BLENDER
    repo_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if repo_root not in sys.path:
        sys.path.insert(0, repo_root)
    module = importlib.import_module(JOBS[args[0]])
    return int(module.main(args[1:]) or 0)


def _run_and_exit():
    try:
        code = main()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except BaseException as e:
        print(f"poseforge batch: error: {type(e).__name__}: {e}", file=sys.stderr)
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    # os._exit: Blender's own shutdown would otherwise turn the code into 0.
    os._exit(code)


if __name__ == "__main__":
    _run_and_exit()
