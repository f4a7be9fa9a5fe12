"""A stand-in for a Blender worker (no bpy): speaks the worker protocol of
``blender_addon/worker.py`` and writes ray-cast raw frames (``benchmark_fixtures``).

Run as ``fake_worker.py [blender-style args...] -- worker ...`` (the runner starts it in
place of a Blender binary; ``--list-devices`` answers that Cycles reports no GPU).
``POSEFORGE_FAKE_HOLD_SCENE=S`` and
``POSEFORGE_FAKE_HOLD_FOR=PATH``: before rendering any frame of scene ``S``, wait (at most
``POSEFORGE_FAKE_HOLD_S`` seconds, default 60) for ``PATH`` to exist, and record in the
frame's meta whether it appeared — a deliberately slow scene that finishes only once an
earlier scene's dataset files were observed. ``POSEFORGE_FAKE_FAIL_KEY=KEY``: answer the
request of frame ``KEY`` with an error (the worker lives on). Every request's frame key
is logged on stderr (the runner's ``.logs/worker-<i>.log``), one ``request KEY`` line each.
"""
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]

PREFIX = "@@poseforge "


def main() -> int:
    from benchmark_fixtures import raycast_raw_frame

    from pipeline.core.io_utils import write_json
    from pipeline.scene.scene_spec import SceneSpec

    hold_scene = int(os.environ.get("POSEFORGE_FAKE_HOLD_SCENE", "-1"))
    hold_for = os.environ.get("POSEFORGE_FAKE_HOLD_FOR")
    hold_s = float(os.environ.get("POSEFORGE_FAKE_HOLD_S", "60"))
    fail_key = os.environ.get("POSEFORGE_FAKE_FAIL_KEY")
    out = sys.stdout
    if "--list-devices" in sys.argv:  # the job's device probe: a machine without a GPU
        out.write(PREFIX + json.dumps({"event": "devices", "devices": {}, "blender_version": "fake"}) + "\n")
        return 0
    out.write(PREFIX + json.dumps({"event": "ready", "pid": os.getpid(), "blender_version": "fake"}) + "\n")
    out.flush()
    for line in sys.stdin:
        request = json.loads(line)
        if request.get("cmd") == "quit":
            break
        spec = SceneSpec.from_dict(request["spec"])
        print(f"request {spec.key}", file=sys.stderr, flush=True)
        if spec.key == fail_key:
            out.write(PREFIX + json.dumps({"id": request.get("id"), "ok": False, "error": "fake failure"}) + "\n")
            out.flush()
            continue
        meta = {"key": spec.key, "renderer": "raycast-test",
                "render_device": {"requested": "cpu", "type": "CPU", "devices": ["fake"]},
                "timings": {"build": 0.0, "render": 0.0, "write": 0.0}}
        if int(spec.frame["scene_id"]) == hold_scene and hold_for:
            deadline = time.time() + hold_s
            while not os.path.exists(hold_for) and time.time() < deadline:
                time.sleep(0.05)
            meta["held_until_seen"] = os.path.exists(hold_for)
        raycast_raw_frame(spec, Path(request["out"]))
        write_json(Path(request["out"]) / "meta.json", meta)
        out.write(PREFIX + json.dumps({"id": request.get("id"), "ok": True, "out": request["out"], "meta": meta,
                                       "seconds": 0.0, "rss_mb": 0.0}) + "\n")
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
