"""Render devices: which Cycles compute backend a job renders on, and how many GPUs.

The choice is plain logic, made here so it is tested without Blender; the worker
(``blender_addon/device.py``) asks Cycles what it reports and applies the choice.

* ``auto`` (the default) — the best GPU backend Cycles reports, in :data:`GPU_BACKENDS`
  order (OptiX > CUDA > HIP > oneAPI > Metal), else the CPU **with a warning**: one line
  per run on the console and in the job log, recorded in ``render_summary.json`` (and
  in each frame's meta; ``dataset.json`` records the device used).
* ``cpu`` — Cycles on the CPU (the reference: RGB byte-identical for a given seed).
* ``optix`` | ``cuda`` | ``hip`` | ``oneapi`` | ``metal`` — that backend; an
  :class:`InputError` when Cycles reports no device of it (never a silent fallback).

Ground truth does not depend on the device: the executor ray casts it (the default) or,
with ``ground_truth="cycles"``, renders its passes (depth, instance ids, amodal masks)
on the CPU whatever renders RGB.
"""
from __future__ import annotations

import json
import subprocess
from dataclasses import asdict, dataclass, field

from ..core.errors import InputError, PoseforgeError

DEVICE_CHOICES = ("auto", "cpu", "cuda", "optix", "hip", "oneapi", "metal")
#: The device word of a job, worker or executor that names none.
DEFAULT_DEVICE = "auto"
#: What Cycles reports, as :func:`probe_devices` returns it: backend name (``"OPTIX"``,
#: ``"CUDA"``...) → names of its GPUs. A mapping keyed by backend, not a record: the
#: keys are whatever the installed Cycles knows.
DeviceListing = dict[str, list[str]]
#: Cycles GPU backends, best first (OptiX uses the RT cores CUDA leaves idle).
GPU_BACKENDS = ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL")


@dataclass
class DeviceChoice:
    """``requested``: the user's word (``auto``, ``cpu``, ``optix``...); ``backend``:
    ``"CPU"`` or one of :data:`GPU_BACKENDS`; ``gpus``: names of that backend's GPUs
    (empty on the CPU); ``warning``: why ``auto`` fell back to the CPU, else ``None``."""

    requested: str
    backend: str
    gpus: list[str] = field(default_factory=list)
    warning: str | None = None

    @property
    def is_gpu(self) -> bool:
        return self.backend != "CPU"

    def to_dict(self) -> dict:
        return asdict(self)


def normalize_device(requested: str | None) -> str:
    """``None`` → ``"auto"`` (the default); other words lower-cased and checked against
    :data:`DEVICE_CHOICES`."""
    word = DEFAULT_DEVICE if requested is None else str(requested).strip().lower()
    if word not in DEVICE_CHOICES:
        raise InputError(f"unknown render device {requested!r} (known: {', '.join(DEVICE_CHOICES)})")
    return word


def is_gpu_request(requested: str | None) -> bool:
    """True for an explicit GPU backend (``auto`` may or may not end on a GPU)."""
    return normalize_device(requested) not in ("cpu", "auto")


def choose_device(requested: str | None, available: DeviceListing | None) -> DeviceChoice:
    """The device to render on.

    ``available``: backend name (``"OPTIX"``, ``"CUDA"``...) → list of GPU names Cycles
    reports for it (CPU entries excluded). Raises :class:`InputError` when an explicit
    backend has no device."""
    word = normalize_device(requested)
    found = {str(k).upper(): list(v) for k, v in (available or {}).items() if v}
    if word == "cpu":
        return DeviceChoice(word, "CPU")
    if word == "auto":
        for backend in GPU_BACKENDS:
            if found.get(backend):
                return DeviceChoice(word, backend, found[backend])
        return DeviceChoice(word, "CPU", warning="device auto: Cycles reports no GPU (OptiX, CUDA, HIP, oneAPI, Metal); "
                                                 "rendering on the CPU")
    backend = word.upper()
    if not found.get(backend):
        have = ", ".join(f"{k} ({len(v)})" for k, v in sorted(found.items())) or "no GPU at all"
        raise InputError(f"render device {word}: Cycles reports no {backend} device (it reports {have}); "
                         f"use --device auto to fall back to the CPU")
    return DeviceChoice(word, backend, found[backend])


def gpu_indices(choice: DeviceChoice, workers: int) -> list[int | None]:
    """GPU index of each of ``workers`` local workers (round robin over the GPUs of the
    chosen backend); ``[None] * workers`` on the CPU."""
    if not choice.is_gpu or not choice.gpus:
        return [None] * int(workers)
    return [i % len(choice.gpus) for i in range(int(workers))]


def probe_devices(command: list[str], env: dict[str, str] | None = None, timeout_s: float = 120.0) -> DeviceListing:
    """Ask a worker what Cycles reports: runs ``command + ["--list-devices"]`` (a worker
    command of :func:`~pipeline.jobs.worker_process.worker_command`) and returns
    backend → GPU names. A :class:`PoseforgeError` when the probe fails."""
    from .worker_process import PREFIX, REPO_ROOT

    try:
        proc = subprocess.run(list(command) + ["--list-devices"], capture_output=True, text=True, env=env,
                              cwd=str(REPO_ROOT), timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise PoseforgeError(f"cannot start a Blender worker ({command[0]}) to probe the render devices: {e}") from None
    for line in proc.stdout.splitlines():
        if line.startswith(PREFIX):
            answer = json.loads(line[len(PREFIX):])
            if "devices" in answer:
                return {k: list(v) for k, v in answer["devices"].items()}
    tail = (proc.stderr or "").strip().splitlines()[-1:] or ["no output"]
    raise PoseforgeError(f"render device probe failed (exit {proc.returncode}): {tail[0]}")
