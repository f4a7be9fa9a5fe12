"""Cycles compute devices: what this Blender reports, and switching a scene onto one.

The choice itself (``auto`` → best GPU backend or CPU with a warning) is
:func:`pipeline.jobs.devices.choose_device`; this module only talks to Cycles through
``bpy.context.preferences.addons['cycles'].preferences`` (Blender 5.0: ``refresh_devices``
then ``get_devices_for_type``; ``compute_device_type``; ``devices[i].use``) and the
scene's ``cycles.device`` / ``cycles.denoising_use_gpu``.
"""
import bpy

from pipeline.jobs.devices import GPU_BACKENDS, choose_device


def _prefs():
    return bpy.context.preferences.addons["cycles"].preferences


def cycles_gpus() -> dict:
    """Backend → names of the GPU devices Cycles reports for it (CPU entries dropped;
    backends without a device omitted)."""
    prefs = _prefs()
    prefs.refresh_devices()
    out = {}
    for backend in GPU_BACKENDS:
        try:
            devices = prefs.get_devices_for_type(backend)
        except (TypeError, ValueError, RuntimeError):  # a backend this build lacks
            continue
        names = [d.name for d in devices if d.type == backend]
        if names:
            out[backend] = names
    return out


def _gpu_entries(prefs, backend: str) -> list:
    return [d for d in prefs.get_devices_for_type(backend) if d.type == backend]


def configure_device(scene, requested: str, gpu_index=None) -> dict:
    """Point ``scene`` at the device ``requested`` (a :data:`pipeline.jobs.devices.DEVICE_CHOICES`
    word) and return the record that goes into every frame's meta::

        {"requested": "auto", "type": "CPU" | "OPTIX" | ..., "devices": [names used],
         "denoise_on_gpu": bool, "ground_truth": "CPU", "warning": str | None}

    ``gpu_index``: use only that GPU of the backend (one worker per GPU); ``None``: all
    of them (under Ray, the GPUs the scheduler left visible). CPU devices never join a
    GPU render (mixing them would make frames depend on the machine's core count)."""
    prefs = _prefs()
    choice = choose_device(requested, cycles_gpus())
    used = []
    if choice.is_gpu:
        prefs.compute_device_type = choice.backend
        gpus = _gpu_entries(prefs, choice.backend)
        pick = None if gpu_index is None else int(gpu_index) % len(gpus)
        for d in prefs.devices:
            d.use = False
        for k, d in enumerate(gpus):
            d.use = pick is None or k == pick
            if d.use:
                used.append(d.name)
        scene.cycles.device = "GPU"
        # OIDN on the GPU where Cycles offers it (OptiX/CUDA/HIP/oneAPI/Metal builds with it).
        scene.cycles.denoising_use_gpu = bool(prefs.has_oidn_gpu_devices())
    else:
        scene.cycles.device = "CPU"
        scene.cycles.denoising_use_gpu = False
        used = [d.name for d in prefs.devices if d.type == "CPU"][:1]
    return {"requested": choice.requested, "type": choice.backend, "devices": used,
            "denoise_on_gpu": bool(scene.cycles.denoising_use_gpu), "ground_truth": "CPU",
            "warning": choice.warning}


def use_cpu_for_ground_truth(scene) -> None:
    """Ground-truth passes render on the CPU whatever device renders RGB, so masks and
    depth are the same on every machine (each render call builds its own session, so
    switching costs no extra scene sync)."""
    scene.cycles.device = "CPU"


def use_render_device(scene, record: dict) -> None:
    """Back to the device of ``record`` (from :func:`configure_device`) for RGB / IR."""
    scene.cycles.device = "CPU" if record.get("type", "CPU") == "CPU" else "GPU"
