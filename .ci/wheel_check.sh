#!/usr/bin/env bash
# A non-editable install works: build the poseforge wheel, install it with its
# dependencies into a fresh venv (no --system-site-packages), and run a tiny
# ingest -> render -> validate -> predict -> eval from a folder outside the source tree,
# so templates, sensor profiles and the Blender batch script must come from the package.
#
# Dependencies take their versions from constraints.txt and are installed offline from a wheel cache ($POSEFORGE_WHEELHOUSE, default
# ~/.cache/poseforge/wheelhouse), filled by `pip download` only when something is missing
# (the bpy wheel alone is ~350 MB), so a second run downloads nothing; no bytecode is
# compiled at install (bpy and scipy hold thousands of modules; this run imports few).
set -euo pipefail
cd "$(dirname "$0")/.."
REPO="$(pwd)"
LOCK="$REPO/constraints.txt"
PY="${PY:-python3.11}"
BUILD_PY="${BUILD_PY:-$REPO/.venv/bin/python}"
WHEELHOUSE="${POSEFORGE_WHEELHOUSE:-$HOME/.cache/poseforge/wheelhouse}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/poseforge-wheel.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
t0=$SECONDS
quiet_pip() { grep -v "is ignored: it is neither a file nor a directory" || true; }

echo "wheel check: building the wheel"
rm -rf build/lib build/bdist.*   # stale build output would leak into the wheel
"$BUILD_PY" -m pip wheel --no-deps -q --build-constraint "$LOCK" -w "$WORK/dist" . 2>&1 | quiet_pip
rm -rf build/lib build/bdist.*
WHEEL="$(ls "$WORK"/dist/poseforge-*.whl)"

echo "wheel check: installing $(basename "$WHEEL") into a fresh venv"
"$PY" -m venv "$WORK/venv"
VPIP=("$WORK/venv/bin/python" -m pip --disable-pip-version-check)
LOCKED=(-c "$LOCK")   # the versions CI tested (constraints.txt), not whatever resolves today
mkdir -p "$WHEELHOUSE"
if ! "${VPIP[@]}" install -q --no-compile --no-index --find-links "$WHEELHOUSE" "${LOCKED[@]}" "$WHEEL[blender]" 2>"$WORK/offline.log"; then
    echo "wheel check: filling the wheel cache $WHEELHOUSE"
    "${VPIP[@]}" download -q -d "$WHEELHOUSE" "${LOCKED[@]}" "$WHEEL[blender]" 2>&1 | quiet_pip
    rm -f "$WHEELHOUSE"/poseforge-*.whl   # the package itself always comes from this build
    "${VPIP[@]}" install -q --no-compile --no-index --find-links "$WHEELHOUSE" "${LOCKED[@]}" "$WHEEL[blender]" 2>&1 | quiet_pip
fi
"$WORK/venv/bin/python" -c "import pipeline" || { echo "wheel check: install failed"; cat "$WORK/offline.log"; exit 1; }
echo "wheel check: installed in $((SECONDS - t0)) s"
PF="$WORK/venv/bin/poseforge"

# Nothing below may see the source tree: run from elsewhere, with no PYTHONPATH.
mkdir -p "$WORK/run" && cd "$WORK/run"
unset PYTHONPATH
"$WORK/venv/bin/python" - <<'PY'
import pipeline, sys
from pipeline.core.resources import batch_script, data_file
site = [p for p in sys.path if p.endswith("site-packages")][0]
for path in (pipeline.__file__, data_file("scene_templates/benchmark.yaml"),
             data_file("configs/sensors/d415.yaml"), batch_script()):
    assert str(path).startswith(site), f"{path} is not inside the installed package ({site})"
print("wheel check: package data resolved inside", site)
PY
"$PF" samples --out samples >/dev/null
"$PF" ingest samples/mug.glb samples/bottle.glb --catalog cat --workers 1 >/dev/null
if ! "$PF" render benchmark --catalog cat --out ds --split all --views 1 --candidates 20 \
        --visibility 1,0.5 --resolution 96x72 --samples 1 --denoiser none --quiet; then
    tail -n 40 ds/.poseforge/raw/.logs/*.log ds/report.md 2>/dev/null || true
    exit 1
fi
"$PF" validate ds
"$PF" predict --dataset ds --method noisy-oracle --out preds.json
"$PF" eval --dataset ds --results preds.json --no-plots --out eval >/dev/null
test -s eval/results.json || { echo "wheel check: eval wrote no results.json"; ls eval; exit 1; }
echo "wheel check: passed in $((SECONDS - t0)) s"
