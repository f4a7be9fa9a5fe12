#!/usr/bin/env bash
# GPU check of `poseforge render --device` (issue 11): one short, prepared run.
#
# Renders the same small benchmark (built-in sample catalog, one object, 2 views x 4
# visibility levels = 8 images, 640x480, 16 spp + OIDN) with --device $GPU_DEVICE and
# with --device cpu, then
#   * checks ground truth is identical: every mask, mask_visib, depth_gt PNG and
#     scene_gt / scene_gt_info / scene_camera JSON byte for byte (GT renders on the CPU
#     whatever the device, so this must hold exactly);
#   * checks RGB is close: PSNR per image (path tracing on another device differs in
#     rounding only; >= 30 dB expected, identical pixels not);
#   * prints seconds per image on each device, the render device recorded in
#     dataset.json, and runs bench/bench_floor.py on the GPU (ratio and images/s);
#   * then bench/bench_floor_ab.py on the GPU (AB=0 skips it): poseforge against plain bpy
#     on the same scenes, interleaved, near-free and full settings, benchmark and DR, the
#     marginal cost per image and peak RSS per process kind: the GPU figures of issue 18.
#
# Usage (repository root, on a machine with an NVIDIA GPU):
#     bench/gpu_check.sh                  # optix, falling back to cuda if OptiX is absent
#     GPU_DEVICE=cuda bench/gpu_check.sh
#     PYTHON=/path/to/python bench/gpu_check.sh   (default: .venv/bin/python)
# Needs the bpy wheel (its Linux build ships the CUDA/OptiX kernels) and poseforge's
# dependencies; nothing is downloaded. Takes about 2-4 minutes on one H100 + 16 cores
# (plus about 10 for the A/B runs).
# Exit code 0 when GT is identical and RGB close, 1 otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
WORK=${WORK:-$(mktemp -d /tmp/pf_gpu_check.XXXXXX)}
GPU_DEVICE=${GPU_DEVICE:-optix}
RES=${RES:-640x480}          # a dry run on a CPU-only machine: GPU_DEVICE=auto RES=160x120 SAMPLES=4
SAMPLES=${SAMPLES:-16}
FLOOR_IMAGES=${FLOOR_IMAGES:-4}
echo "work folder: $WORK"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || echo "(no nvidia-smi)"

# What Cycles reports (the job's own probe); fall back from optix to cuda when needed.
DEVICES=$("$PY" blender_addon/batch.py worker --list-devices 2>/dev/null | sed -n 's/^@@poseforge //p')
echo "Cycles reports: $DEVICES"
if [ "$GPU_DEVICE" = optix ] && ! echo "$DEVICES" | grep -q '"OPTIX"'; then
  echo "no OptiX device: using cuda"; GPU_DEVICE=cuda
fi

"$PY" - "$WORK" <<'EOF'
import sys
from pathlib import Path
sys.path[:0] = [".", "bench"]
from bench_render import make_catalog
make_catalog(Path(sys.argv[1]))
EOF
OBJ=$("$PY" -c "import json,sys; print(sorted(json.load(open(sys.argv[1]))['records'])[0])" "$WORK/catalog/catalog.json")

run() {  # run DEVICE OUT
  local t0 t1
  t0=$(date +%s.%N)
  "$PY" -m pipeline render benchmark --catalog "$WORK/catalog" --out "$2" --objects "$OBJ" --views 2 \
    --visibility 1,0.75,0.5,0.25 --candidates 100 --resolution "$RES" --samples "$SAMPLES" --depth ideal --split all --device "$1" --quiet
  t1=$(date +%s.%N)
  echo "$1: $("$PY" -c "print(f'{($t1 - $t0) / 8:.3f}')") s/image end to end (8 images)"
}
run "$GPU_DEVICE" "$WORK/gpu"
run cpu "$WORK/cpu"

status=0
"$PY" - "$WORK" <<'EOF' || status=1
import json, sys
from pathlib import Path
import numpy as np
from PIL import Image
work = Path(sys.argv[1])
gpu, cpu = work / "gpu", work / "cpu"
gt_dirs = ("mask", "mask_visib", "depth_gt", "depth")
same, differ = 0, []
for p in sorted(cpu.glob("*/*/*")):
    if p.relative_to(cpu).parts[0] in ("models", "camera_plans", ".poseforge"):
        continue
    files = [p] if p.is_file() and p.suffix == ".json" else (sorted(p.iterdir()) if p.name in gt_dirs else [])
    for f in files:
        r = f.relative_to(cpu)
        if (gpu / r).read_bytes() == f.read_bytes():
            same += 1
        else:
            differ.append(str(r))
psnr = []
for f in sorted(cpu.glob("*/*/rgb/*.png")):
    a = np.asarray(Image.open(f), dtype=np.float64)
    b = np.asarray(Image.open(gpu / f.relative_to(cpu)), dtype=np.float64)
    mse = np.mean((a - b) ** 2)
    psnr.append(99.0 if mse == 0 else 10 * np.log10(255.0 ** 2 / mse))
for name, d in (("gpu", gpu), ("cpu", cpu)):
    s = json.loads((d / "render_summary.json").read_text())
    ds = json.loads((d / "dataset.json").read_text())
    print(f"{name}: render_device {ds.get('render_device')}, seconds per image {s['seconds_per_image']}, "
          f"worker peak RSS {s['render_job'].get('peak_rss_mb')} MB, warnings {s.get('warnings')}")
print(f"ground truth: {same} files identical, {len(differ)} differ {differ[:5]}")
print(f"RGB PSNR gpu vs cpu: min {min(psnr):.1f} dB, median {float(np.median(psnr)):.1f} dB over {len(psnr)} images")
ok = not differ and same > 0 and min(psnr) >= 30.0
print("GPU CHECK", "PASSED" if ok else "FAILED")
sys.exit(0 if ok else 1)
EOF
echo "--- floor ratio on the GPU (bench/bench_floor.py --device $GPU_DEVICE --images $FLOOR_IMAGES)"
"$PY" bench/bench_floor.py --images "$FLOOR_IMAGES" --device "$GPU_DEVICE" --resolution "$RES" --samples "$SAMPLES" \
  --work "$WORK/floor" || status=1
if [ "${AB:-1}" != 0 ]; then
  echo "--- poseforge vs plain bpy on the GPU, A/B (bench/bench_floor_ab.py --device $GPU_DEVICE)"
  "$PY" bench/bench_floor_ab.py --device "$GPU_DEVICE" --ground-truth raycast,cycles --work "$WORK/ab" \
    --json "$WORK/ab.json" || status=1
fi
exit $status
