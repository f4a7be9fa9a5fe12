"""The ``worker`` batch job: a persistent Blender process rendering scene specs.

Protocol (JSON lines)::

    stdin : {"id": any, "spec": {...SceneSpec dict...}, "out": "/path/frame_dir"}
            {"cmd": "quit"}                      (or end of input)
    stdout: @@poseforge {"event": "ready", "pid": ..., "blender_version": "5.0.1", "device": {...}}
            @@poseforge {"id": ..., "ok": true, "out": ..., "meta": {...}, "seconds": s, "cpu_s": c,
                         "rss_mb": m, "peak_rss_mb": p}
            @@poseforge {"id": ..., "ok": false, "error": "one line", "traceback": "...", "rss_mb": m}

``seconds`` is the request's wall time, ``cpu_s`` the worker's CPU time for it (all its
threads: what a benchmark on a shared machine can trust). Protocol lines go to the
process's original stdout, which is set aside at start-up; file descriptor 1 is then
pointed at stderr, so whatever Blender prints ("Saved: ...",
importer logs) lands on stderr and can never be mistaken for an answer. Each answer
also carries the unique prefix :data:`PREFIX`.

A spec that fails is answered with ``ok: false`` and the worker goes on; a request line
that is not a JSON object is a protocol error: the worker answers it and exits 1.
When a spec's objects and support differ from the previous one's, the executor removes
every per-spec object and purges orphan data first, so memory stays flat.

Options: ``--threads N`` (Cycles threads), ``--library-size N`` (catalog models kept
imported), ``--device WORD`` (``cpu`` | ``auto`` | ``optix`` | ``cuda`` | ``hip`` |
``oneapi`` | ``metal``, :mod:`pipeline.jobs.devices`), ``--gpu-index I`` (the one GPU
this worker uses), ``--ground-truth cycles|raycast`` and ``--no-scene-reuse`` (build every
spec from scratch; by default consecutive views of one scene share the built objects,
:class:`.executor.Executor`); the ready event carries the ``device`` record. ``--list-devices``
answers ``{"devices": {backend: [GPU names]}}`` and exits (the job's probe). For tests of the job runner,
``POSEFORGE_WORKER_DIE_AFTER=N`` makes the worker exit abruptly (code 3, no answer)
when request N+1 arrives — a crash in the middle of a job.
"""
import argparse
import json
import os
import sys
import time
import traceback

PREFIX = "@@poseforge "


def rss_mb() -> float:
    """Resident set size of this process in MiB (Linux ``/proc``; 0 where unknown)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / (1024.0 * 1024.0)
    except (OSError, ValueError, IndexError):
        return 0.0


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far in MiB (``getrusage``; 0 where unknown)."""
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    except (ImportError, OSError):
        return 0.0


def _protocol_stream():
    """Set fd 1 aside for answers and point fd 1 (and ``sys.stdout``) at stderr."""
    sys.stdout.flush()
    proto = os.fdopen(os.dup(1), "w", buffering=1, encoding="utf-8")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return proto


def _answer(stream, obj):
    stream.write(PREFIX + json.dumps(obj) + "\n")
    stream.flush()


def main(argv) -> int:
    from pipeline.scene.raw_frame import GROUND_TRUTH_METHODS

    parser = argparse.ArgumentParser(prog="batch.py worker", description="persistent scene-spec render worker")
    parser.add_argument("--threads", type=int, default=None, help="Cycles CPU threads (default: all cores)")
    parser.add_argument("--library-size", type=int, default=None,
                        help="catalog models kept imported between specs (default: executor's)")
    parser.add_argument("--device", default="auto", help="render device: auto | cpu | optix | cuda | hip | oneapi | metal")
    parser.add_argument("--gpu-index", type=int, default=None, help="use only this GPU of the backend")
    parser.add_argument("--list-devices", action="store_true", help="print the GPUs Cycles reports and exit")
    parser.add_argument("--ground-truth", choices=GROUND_TRUTH_METHODS, default=GROUND_TRUTH_METHODS[0],
                        help="depth / ids / amodal by Embree ray casting (default) or by 1-spp Cycles renders")
    parser.add_argument("--no-scene-reuse", action="store_true",
                        help="build every spec from scratch (default: keep the objects and support while the next "
                             "spec has the same ones, and Cycles' data between renders)")
    args = parser.parse_args(argv)
    extra = os.environ.get("POSEFORGE_EXTRA_SYS_PATH")
    if extra:  # a Blender binary's own Python: reach the venv's trimesh & co (same CPython minor)
        sys.path.extend(p for p in extra.split(os.pathsep) if p and p not in sys.path)
    die_after = int(os.environ.get("POSEFORGE_WORKER_DIE_AFTER", "-1"))

    proto = _protocol_stream()
    stdin = sys.stdin
    import bpy

    if args.list_devices:
        from .device import cycles_gpus

        _answer(proto, {"event": "devices", "devices": cycles_gpus(), "blender_version": bpy.app.version_string})
        return 0

    from pipeline.core.threads import limit_native_threads

    from .executor import DEFAULT_LIBRARY_SIZE, Executor

    limit_native_threads()  # one BLAS thread: the executor's numpy work runs beside Cycles'

    executor = Executor(threads=args.threads, library_size=args.library_size or DEFAULT_LIBRARY_SIZE,
                        device=args.device, gpu_index=args.gpu_index, ground_truth=args.ground_truth,
                        reuse=not args.no_scene_reuse)
    _answer(proto, {"event": "ready", "pid": os.getpid(), "blender_version": bpy.app.version_string,
                    "rss_mb": round(rss_mb(), 1), "device": executor.device})
    served = 0
    for line in stdin:
        line = line.strip()
        if not line:
            continue
        try:
            request = json.loads(line)
            if not isinstance(request, dict):
                raise ValueError("a request must be a JSON object")
        except ValueError as e:
            _answer(proto, {"id": None, "ok": False, "error": f"protocol error: {e}", "fatal": True})
            return 1
        if request.get("cmd") == "quit":
            break
        if served == die_after:
            os._exit(3)
        rid = request.get("id")
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            if "spec" not in request or "out" not in request:
                raise ValueError("a request needs 'spec' and 'out'")
            meta = executor.execute(request["spec"], request["out"])
            _answer(proto, {"id": rid, "ok": True, "out": request["out"], "meta": meta,
                            "seconds": round(time.perf_counter() - t0, 6), "cpu_s": round(time.process_time() - c0, 6),
                            "rss_mb": round(rss_mb(), 1), "peak_rss_mb": round(peak_rss_mb(), 1)})
        except Exception as e:
            _answer(proto, {"id": rid, "ok": False, "error": f"{type(e).__name__}: {e}".splitlines()[0],
                            "traceback": traceback.format_exc(), "seconds": round(time.perf_counter() - t0, 6),
                            "rss_mb": round(rss_mb(), 1)})
        served += 1
    return 0
