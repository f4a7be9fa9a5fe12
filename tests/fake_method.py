"""A pose method speaking poseforge's JSON-lines protocol (pipeline/adapters/command.py),
for driving ``poseforge predict --method command`` through the CLI in tests.

It checks that every request carries what its mode gives and nothing more (it answers
``{"error": ...}`` naming the offending key otherwise), then predicts from the depth
alone: ``t`` = the centroid of the masked depth points, ``R`` = identity, ``size`` = 0.1 m
cubed (``--no-size``: no size). Pairs are answered with the identity rotation.
Its log lines on stdout must not disturb the protocol."""
import json
import sys

import cv2
import numpy as np

COMMON = {"obj_id", "inst", "mask_visib_path", "bbox_visib"}
ALLOWED = {
    "category-level": COMMON | {"category"},
    "model-based": COMMON | {"model_path", "model_glb_path"},
    "reference-based": COMMON | {"anchor"},
    "generated-model": COMMON | {"anchor", "generated_model_path"},
}
REQUIRED = {"model-based": {"model_path"}, "reference-based": {"anchor"},
            "generated-model": {"anchor", "generated_model_path"}}
VIEW = {"scene_id", "im_id", "inst", "obj_id", "K", "width", "height", "rgb_path", "depth_path", "depth_scale",
        "mask_visib_path", "bbox_visib"}


def problem(req: dict) -> str | None:
    mode = req.get("mode")
    if req["type"] == "pair":
        for side in ("ref", "query"):
            extra = set(req[side]) - VIEW
            if extra:
                return f"pair {side} view carries {sorted(extra)}"
        return None
    for inst in req["instances"]:
        keys = set(inst)
        if keys - ALLOWED[mode]:
            return f"{mode} instance carries {sorted(keys - ALLOWED[mode])}"
        if REQUIRED.get(mode, set()) - keys:
            return f"{mode} instance lacks {sorted(REQUIRED[mode] - keys)}"
        if "anchor" in inst and not {"R", "t", "depth_path"} <= set(inst["anchor"]):
            return "anchor without its pose or depth"
    return None


def centroid(req: dict, inst: dict) -> list:
    depth = cv2.imread(req["depth_path"], cv2.IMREAD_UNCHANGED).astype(np.float64) * req["depth_scale"] / 1000.0
    mask = cv2.imread(inst["mask_visib_path"], cv2.IMREAD_GRAYSCALE) > 127
    v, u = np.nonzero(mask & (depth > 0))
    z = depth[v, u]
    K = np.asarray(req["K"])
    return [float(np.mean((u - K[0, 2]) * z / K[0, 0])), float(np.mean((v - K[1, 2]) * z / K[1, 1])), float(np.mean(z))]


def main() -> int:
    with_size = "--no-size" not in sys.argv
    print("fake method: ready", flush=True)  # logging on stdout
    for line in sys.stdin:
        req = json.loads(line)
        if req["type"] == "end":
            break
        bad = problem(req)
        if bad:
            print(json.dumps({"error": bad}), flush=True)
        elif req["type"] == "pair":
            print(json.dumps({"R": np.eye(3).tolist()}), flush=True)
        else:
            preds = []
            for inst in req["instances"]:
                p = {"obj_id": inst["obj_id"], "inst": inst["inst"], "R": np.eye(3).tolist(), "t": centroid(req, inst)}
                if with_size:
                    p["size"] = [0.1, 0.1, 0.1]
                preds.append(p)
            print(json.dumps({"predictions": preds}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
