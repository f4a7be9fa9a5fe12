"""FoundationPose (NVlabs/FoundationPose): demo folders out, ``ob_in_cam`` poses back.

Checked against **NVlabs/FoundationPose at commit bf251834** (2025-02-04), files
``run_demo.py`` (``--mesh_file``, ``--test_scene_dir``, ``--est_refine_iter``,
``--debug``, ``--debug_dir``; it empties ``<debug_dir>`` and writes
``<debug_dir>/ob_in_cam/<id_str>.txt``, the 4x4 pose of the mesh *as loaded* by
``trimesh.load(mesh_file)``, via ``np.savetxt``; the reader is made with
``shorter_side=None, zfar=inf``), ``datareader.py`` (``YcbineoatReader``: ``rgb/*.png``
sorted, ``id_str`` = the file name without ``.png``; ``cam_K.txt`` read by
``np.loadtxt(...).reshape(3, 3)``; depth = ``cv2.imread(<rgb path with 'rgb'→'depth'>, -1)
/ 1e3``, i.e. uint16 PNG in **millimetres** → metres, values below 0.001 m set to 0; mask =
``cv2.imread(<rgb path with 'rgb'→'masks'>, -1)``, the first channel with a non-zero sum
when it has three, any value > 0 is the object) and ``estimater.py`` (``register``:
with fewer than 4 mask pixels of valid depth after its 2-pixel depth erosion it answers
the identity rotation at a translation guessed from the mask: an answer, scored, not a
crash). The demo registers on frame 0's mask and tracks the later frames.

Written by :func:`export_foundationpose` under ``out``::

    meshes/obj_XXXXXX/obj_XXXXXX.obj   # the textured model (models_textured/ or models/obj_XXXXXX.glb,
                                       #   canonical frame, metres) as OBJ + MTL + texture, when the
                                       #   dataset has one whose extents match the PLY's;
    meshes/obj_XXXXXX/obj_XXXXXX.ply   # otherwise the BOP model PLY scaled to METRES, canonical frame
    <folder>/rgb/<im:06d>.png          # the dataset's RGB
    <folder>/depth/<im:06d>.png        # uint16, millimetres (0 = no data), from --depth-dir
    <folder>/masks/<im:06d>.png        # 0/255, the instance's visible mask (mask_visib)
    <folder>/cam_K.txt                 # 3x3 K
    <folder>/mesh/                     # relative symlink to meshes/obj_XXXXXX/ (a copy with copy_meshes)
    run_foundationpose.sh              # run_demo.py on every folder, from the FoundationPose checkout
    poseforge_foundationpose.json      # manifest: folders → (scene_id, obj_id, frames: im_id, inst)

``per="frame"`` (default) makes one folder per GT instance and image (one frame: the demo
*registers* it — right for a benchmark, whose views are independent); ``per="scene"`` one
folder per (scene, obj_id) with all its images (the demo registers the first and tracks
the rest — for video-like scenes). Instances with an empty visible mask are not exported
(the demo cannot register them) and are listed under ``skipped`` in the manifest; input
that cannot be read (a missing mask, a broken scene file) is left out and named under
``problems``, and the rest is exported.

Poses back (:func:`import_foundationpose`): ``x_cam = T x_mesh`` with the mesh in metres;
``x_mesh = M x_canonical`` with ``M = T_canonical_to_mesh`` from the manifest (identity
for the meshes written here) gives ``R, t`` of the canonical frame (metres), poseforge's
convention. The size of each prediction is the model's (``models_info``): a model-based
method is given the model.

Note the reader replaces **every** ``rgb`` in the image path, so the export path must not
contain ``rgb`` anywhere (refused here) and must keep that property if moved.
"""
from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset
from ..bop.schema import SCENE_CAMERA_FILE
from ..bop.writer import encode_png
from ..core.errors import InputError, PoseforgeError
from ..core.frames import M_TO_MM, snap_rotation
from ..core.io_utils import atomic_path, read_json, write_bytes, write_json
from ..evaluation.predictions import Prediction
from .common import (
    ImportReport,
    model_size_m,
    place_dir,
    pose_in_canonical,
    refuse_rgb_in_path,
    write_rgb_png,
)

MANIFEST = "poseforge_foundationpose.json"
MANIFEST_FORMAT = "poseforge.foundationpose-export/1"
RUN_SCRIPT = "run_foundationpose.sh"
POSES_SUBDIR = "fp_out/ob_in_cam"  # run_foundationpose.sh passes --debug_dir <folder>/fp_out
PER_MODES = ("frame", "scene")


def depth_mm_to_png(depth_mm: np.ndarray) -> np.ndarray:
    """``(h, w)`` float mm → ``(h, w)`` uint16 mm, FoundationPose's depth PNG (rounded to
    1 mm; beyond 65.535 m, negative or non-finite → 0 = no data)."""
    d = np.rint(np.asarray(depth_mm, dtype=np.float64))
    d[~np.isfinite(d) | (d < 0) | (d > 65535)] = 0
    return d.astype(np.uint16)


TEXTURED_MODEL_DIRS = ("models_textured", "models")  # <dir>/obj_XXXXXX.glb: canonical frame, metres
TEXTURE_EXTENT_TOL_M = 1e-3


def _write_fp_mesh(ds: BopDataset, obj_id: int, dst_dir: Path) -> tuple[str, str, str | None]:
    """The object's mesh for FoundationPose in ``dst_dir``, metres, canonical frame:
    ``(file name, source path, note)``. A textured GLB is preferred (FoundationPose
    renders its texture) when its box matches the BOP model's; otherwise the PLY / 1000."""
    import trimesh

    model = ds.model(obj_id)
    lo, hi = np.asarray(model.bounds) / M_TO_MM
    note = None
    for d in TEXTURED_MODEL_DIRS:
        glb = ds.root / d / f"obj_{obj_id:06d}.glb"
        if not glb.is_file():
            continue
        try:
            mesh = trimesh.load_mesh(glb, process=False)
        except Exception as e:  # trimesh raises many kinds
            note = f"obj_id {obj_id}: textured model {glb} unreadable ({e}); the PLY is used"
            break
        off = max(np.abs(np.asarray(mesh.bounds) - np.stack([lo, hi])).max(), 0.0)
        if off > TEXTURE_EXTENT_TOL_M or getattr(mesh.visual, "kind", None) != "texture":
            note = (f"obj_id {obj_id}: textured model {glb} not used ("
                    + (f"its box differs from the PLY's by {off * 1000:.1f} mm" if off > TEXTURE_EXTENT_TOL_M
                       else "no texture") + "); the PLY is used")
            break
        dst_dir.mkdir(parents=True, exist_ok=True)
        name = f"obj_{obj_id:06d}.obj"
        mesh.export(dst_dir / name)  # writes the .mtl and texture image beside it
        return name, str(glb), None
    mesh = model.copy()
    mesh.apply_scale(1.0 / M_TO_MM)  # FoundationPose works in metres (depth / 1e3)
    name = f"obj_{obj_id:06d}.ply"
    with atomic_path(dst_dir / name) as tmp:
        mesh.export(tmp, file_type="ply")
    return name, str(ds.model_path(obj_id)), note


def _frames_of(ds: BopDataset, scene_id: int, mask_dir: str):
    """``[(im_id, inst, obj_id, mask path)]`` of a scene's GT instances, in image order."""
    out = []
    for im_id in ds.image_ids(scene_id):
        for g in ds.gt(scene_id, im_id):
            mask_path = ds.scene_dir(scene_id) / mask_dir / f"{im_id:06d}_{g.index:06d}.png"
            out.append((im_id, g.index, g.obj_id, mask_path))
    return out


def export_foundationpose(ds: BopDataset, out: str | Path, per: str = "frame", mask_dir: str = "mask_visib",
                          copy_meshes: bool = False) -> dict:
    """Write ``ds`` as FoundationPose demo folders under ``out`` (layout above); returns
    the manifest. ``ds.depth_dir`` chooses the depth written (``depth`` = sensor)."""
    import cv2

    if per not in PER_MODES:
        raise PoseforgeError(f"per must be one of {PER_MODES}, got {per!r}")
    out = Path(out)
    refuse_rgb_in_path(out, "FoundationPose", "datareader.YcbineoatReader finds masks/ and depth/ by replacing "
                                              "every 'rgb' in the image path")
    out.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple, list] = {}  # (folder, scene, obj) → [(im, inst, mask path)]
    # skipped: nothing to register on; problems: broken input, named
    skipped: list[dict] = []
    problems: list[str] = []
    notes: list[str] = []
    for scene_id in ds.scene_ids():
        try:
            scene_frames = _frames_of(ds, scene_id, mask_dir)
        except InputError as e:
            problems.append(str(e))
            continue
        for im_id, inst, obj_id, mask_path in scene_frames:
            mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE) if mask_path.is_file() else None
            if mask is None:
                problems.append(str(InputError(f"mask of image {im_id} instance {inst} missing or unreadable", mask_path)))
                continue
            if not mask.any():
                skipped.append({"scene_id": scene_id, "im_id": im_id, "inst": inst, "obj_id": obj_id,
                                "reason": f"empty {mask_dir} mask"})
                continue
            if per == "frame":
                name = f"scene{scene_id:06d}_im{im_id:06d}_inst{inst:03d}_obj{obj_id:06d}"
            else:
                name = f"scene{scene_id:06d}_obj{obj_id:06d}"
            groups.setdefault((name, scene_id, obj_id), []).append((im_id, inst, mask_path))
    folders = []
    meshes: dict[int, Path] = {}
    for (name, scene_id, obj_id), frames in sorted(groups.items()):
        try:
            folders.append(_write_folder(ds, out, name, scene_id, obj_id, frames, meshes, copy_meshes, problems, notes))
        except InputError as e:  # one broken object or scene never stops the others
            problems.append(str(e))
    manifest = {
        "format": MANIFEST_FORMAT, "dataset": str(ds.root.resolve()), "split": ds.split, "depth_dir": ds.depth_dir,
        "mask_dir": mask_dir, "per": per, "mesh_units": "m",
        "T_canonical_to_mesh": np.eye(4).tolist(),  # x_mesh = M x_canonical (the meshes here: canonical, metres)
        "poses_subdir": POSES_SUBDIR, "folders": folders, "skipped": skipped, "problems": problems,
        "notes": notes,
    }
    write_json(out / MANIFEST, manifest)
    _write_run_script(out, folders)
    return manifest


def _write_folder(ds: BopDataset, out: Path, name: str, scene_id: int, obj_id: int, frames: list, meshes: dict,
                  copy_meshes: bool, problems: list, notes: list) -> dict:
    """One demo folder; a frame that cannot be written is left out and named in ``problems``."""
    import cv2

    if len({im for im, _, _ in frames}) != len(frames):
        twice = sorted({im for im, _, _ in frames if sum(f[0] == im for f in frames) > 1})
        raise InputError(f"scene {scene_id}: obj_id {obj_id} has several instances in images {twice[:5]}; "
                         "use per='frame' (one folder per instance and image)", ds.scene_dir(scene_id))
    Ks = {im: ds.camera_K(scene_id, im) for im, _, _ in frames}
    K = Ks[frames[0][0]]
    if any(not np.allclose(K, K_im) for K_im in Ks.values()):
        raise InputError(f"scene {scene_id}: cam_K changes between images; FoundationPose's demo reads one "
                         "cam_K.txt per folder (use per='frame')", ds.scene_dir(scene_id) / SCENE_CAMERA_FILE)
    if obj_id not in meshes:
        mesh_dir = out / "meshes" / f"obj_{obj_id:06d}"
        file_name, source, note = _write_fp_mesh(ds, obj_id, mesh_dir)
        meshes[obj_id] = (mesh_dir, file_name, source)
        if note:
            notes.append(note)
    folder = out / name
    written = []
    for im_id, inst, mask_path in frames:
        try:
            depth = depth_mm_to_png(ds.depth_mm(scene_id, im_id))
            mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
            write_rgb_png(ds, scene_id, im_id, folder / "rgb" / f"{im_id:06d}.png")
        except InputError as e:
            problems.append(str(e))
            continue
        write_bytes(folder / "depth" / f"{im_id:06d}.png", encode_png(depth))
        write_bytes(folder / "masks" / f"{im_id:06d}.png", encode_png(np.where(mask > 0, 255, 0).astype(np.uint8)))
        written.append({"im_id": im_id, "inst": inst})
    if not written:
        raise InputError(f"scene {scene_id} obj_id {obj_id}: no frame could be written", ds.scene_dir(scene_id))
    with atomic_path(folder / "cam_K.txt") as tmp:
        np.savetxt(tmp, K)
    mesh_dir, file_name, source = meshes[obj_id]
    place_dir(mesh_dir, folder / "mesh", copy=copy_meshes)
    return {"folder": name, "scene_id": scene_id, "obj_id": obj_id, "mesh": f"{name}/mesh/{file_name}",
            "mesh_source": source, "frames": written}


def _write_run_script(out: Path, folders: list) -> None:
    lines = [
        "#!/usr/bin/env bash",
        "# FoundationPose's run_demo.py, unchanged, on every exported folder. Run it from the",
        "# FoundationPose checkout:  cd FoundationPose && bash /path/to/this/run_foundationpose.sh",
        "# Poses land in <folder>/fp_out/ob_in_cam/<im_id>.txt; then: poseforge import foundationpose ...",
        "set -u",
        'HERE="$(cd "$(dirname "$0")" && pwd)"',
        'EST_ITERS="${EST_ITERS:-5}"',
        "run() {",
        '  python run_demo.py --mesh_file "$HERE/$2" --test_scene_dir "$HERE/$1" --est_refine_iter "$EST_ITERS" \\',
        '    --debug 0 --debug_dir "$HERE/$1/fp_out" || echo "poseforge: run_demo.py failed on $1" >&2',
        "}",
    ]
    lines += [f"run {shlex.quote(f['folder'])} {shlex.quote(f['mesh'])}" for f in folders]
    with atomic_path(out / RUN_SCRIPT) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
        tmp.chmod(0o755)


def read_ob_in_cam(path: Path) -> np.ndarray:
    """A FoundationPose pose file → ``(4, 4)`` float (``np.savetxt`` of a 4x4), its rotation
    block snapped to the nearest rotation (FoundationPose writes float32); an invalid one
    (not 16 finite numbers, last row not ``0 0 0 1``, rotation block not a rotation) is an
    :class:`InputError` naming the file."""
    try:
        T = np.loadtxt(path, dtype=np.float64)
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read a 4x4 pose: {e}", path) from None
    if T.size != 16:
        raise InputError(f"expected a 4x4 pose (16 numbers), found {T.size}", path)
    T = T.reshape(4, 4)
    if not np.all(np.isfinite(T)):
        raise InputError("pose has non-finite values", path)
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        raise InputError(f"last row must be 0 0 0 1, found {T[3].tolist()}", path)
    T[:3, :3] = snap_rotation(T[:3, :3], "ob_in_cam rotation", path)
    return T


def read_manifest(export_dir: str | Path) -> dict:
    path = Path(export_dir) / MANIFEST
    m = read_json(path)
    if not isinstance(m, dict) or m.get("format") != MANIFEST_FORMAT or not isinstance(m.get("folders"), list):
        raise InputError(f"not a poseforge FoundationPose export manifest ({MANIFEST_FORMAT})", path)
    try:
        M = np.asarray(m["T_canonical_to_mesh"], dtype=np.float64).reshape(4, 4)
    except (KeyError, ValueError, TypeError):
        raise InputError("T_canonical_to_mesh must be a 4x4 matrix", path) from None
    m["T_canonical_to_mesh"] = M
    return m


def import_foundationpose(export_dir: str | Path, ds: BopDataset, poses_subdir: str | None = None
                          ) -> tuple[list[Prediction], ImportReport]:
    """Predictions (poseforge convention, size = model extents) from the ``ob_in_cam``
    files of an export; missing files and invalid ones are reported, never fatal."""
    export_dir = Path(export_dir)
    manifest = read_manifest(export_dir)
    M = manifest["T_canonical_to_mesh"]
    subdir = poses_subdir or manifest.get("poses_subdir", POSES_SUBDIR)
    report = ImportReport()
    preds: list[Prediction] = []
    for entry in manifest["folders"]:
        try:
            scene_id, obj_id, folder = int(entry["scene_id"]), int(entry["obj_id"]), str(entry["folder"])
            frames = [(int(f["im_id"]), int(f["inst"])) for f in entry["frames"]]
        except (KeyError, TypeError, ValueError):
            raise InputError(f"malformed folder entry {json.dumps(entry)[:80]}", export_dir / MANIFEST) from None
        size = model_size_m(ds, obj_id)
        for im_id, inst in frames:
            report.n_expected += 1
            path = export_dir / folder / subdir / f"{im_id:06d}.txt"
            if not path.is_file():
                report.missing.append(str(path))
                continue
            try:
                gts = ds.gt(scene_id, im_id)
                if inst >= len(gts) or gts[inst].obj_id != obj_id:
                    raise InputError(f"scene {scene_id} image {im_id} instance {inst} is not obj_id {obj_id} in "
                                     f"{ds.root}: the export was made from another dataset", export_dir / MANIFEST)
                T = read_ob_in_cam(path)
            except InputError as e:
                report.problems.append(str(e))
                continue
            R, t = pose_in_canonical(T, M)
            preds.append(Prediction(scene_id, im_id, obj_id, R, t, size=size.copy(), inst=inst))
    return preds, report


def import_foundationpose_bop_yml(path: str | Path, ds: BopDataset) -> tuple[list[Prediction], ImportReport]:
    """Predictions from the YAML FoundationPose's BOP runners write.

    Format taken from **NVlabs/FoundationPose**, ``run_linemod.py`` / ``run_ycb_video.py``:
    ``yaml.safe_dump`` of ``res[video_id][id_str][ob_id] = ob_in_cam (4, 4)``, one
    registration per image (``video_id`` = the BOP scene id, ``id_str`` the image id
    string, ``ob_id`` the obj_id), the mesh being the BOP model / 1000 (``get_gt_mesh``), so
    the pose is already in the canonical frame, metres. Read with ``yaml.safe_load`` (data
    only). Size = the model's extents.
    """
    import yaml

    path = Path(path)
    try:
        res = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise InputError(f"cannot read YAML: {e}", path) from None
    if not isinstance(res, dict):
        raise InputError("expected {video_id: {id_str: {ob_id: 4x4}}}", path)
    report = ImportReport()
    preds: list[Prediction] = []
    for video_id, images in res.items():
        for id_str, objects in (images or {}).items():
            for ob_id, T in (objects or {}).items():
                report.n_expected += 1
                where = f"video {video_id} image {id_str} ob_id {ob_id}"
                try:
                    scene_id, im_id, obj_id = int(video_id), int(id_str), int(ob_id)
                    T = np.asarray(T, dtype=np.float64).reshape(4, 4)
                except (TypeError, ValueError):
                    report.problems.append(str(InputError(f"{where}: ids must be integers and the pose a 4x4", path)))
                    continue
                try:
                    if not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
                        raise InputError(f"{where}: pose must be finite with last row 0 0 0 1", path)
                    R = snap_rotation(T[:3, :3], where, path)
                    size = model_size_m(ds, obj_id)
                except InputError as e:
                    report.problems.append(str(e))
                    continue
                preds.append(Prediction(scene_id, im_id, obj_id, R, T[:3, 3].copy(), size=size))
    return preds, report
