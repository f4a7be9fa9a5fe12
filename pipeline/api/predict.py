"""Run a pose method from Python: every query of a BOP dataset in one query mode →
a predictions JSON (image modes) or a pairs JSON (``relative-rotation``), which
:func:`pipeline.api.evaluate` scores.

::

    from pipeline import api
    api.predict("dataset", "noisy-oracle", "preds.json", api.PredictConfig(options={"rotation_deg": 5.0}))
    api.predict("dataset", "command", "mine.json", api.PredictConfig(
        mode="model-based", options={"cmd": "python my_method.py"}))
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import PoseforgeError
from .guard import refuse_reimported_script

RELATIVE_ROTATION = "relative-rotation"


@dataclass(frozen=True)
class PredictConfig:
    """How :func:`predict` runs. ``mode``: the query mode (``None``: the method's
    first, or ``generated-model`` with a ``generator_cmd``); ``split``: the split folder
    (``None``: test, or the only one); ``name``: the method's row name in tables
    (``None``: the method's, plus the mode when it is not the method's first);
    ``options``: keyword arguments of the method's constructor (see each adapter, e.g.
    ``{"cmd": ..., "timeout_s": ...}`` for ``command``); ``generator_cmd``: image-to-3D
    command of the generated-model mode, run once per object as ``CMD ANCHOR_JSON
    OUT_DIR`` (meshes cached in ``generator_cache``, default ``<out>.generated/``;
    ``generator_timeout_s`` per object)."""

    mode: str | None = None
    split: str | None = None
    name: str | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    generator_cmd: str | None = None
    generator_cache: str | Path | None = None
    generator_timeout_s: float = 3600.0


@dataclass(frozen=True)
class PredictResult:
    """What :func:`predict` wrote: ``out`` (the results JSON), the method's row ``name``,
    its query ``mode``, the ``results`` (predictions or pairs), the queries that
    ``failed`` (``{scene_id, im_id, reason}``) and the objects the generator could not
    make a mesh for (``generation_failures``: ``{scene_id, obj_id, reason}``)."""

    out: Path
    name: str
    mode: str
    results: list[Any]
    failed: list[dict[str, Any]]
    generation_failures: list[dict[str, Any]] = field(default_factory=list)

    @property
    def seconds_per_query(self) -> float | None:
        """Mean seconds per image (image modes: a method answers all targets of an image
        at once) or per pair; ``None`` when no time was recorded."""
        times = [r.time for r in self.results if r.time >= 0]
        if not times:
            return None
        if self.mode == RELATIVE_ROTATION:
            return sum(times) / len(times)
        per_image = {(r.scene_id, r.im_id): r.time for r in self.results if r.time >= 0}
        return sum(per_image.values()) / len(per_image)


def predict(dataset: str | Path, method: str, out: str | Path, config: PredictConfig | None = None,
            log: Callable[[str], None] | None = None) -> PredictResult:
    """Run ``method`` (a name in :data:`pipeline.adapters.REGISTRY`) on every query of
    the BOP dataset folder ``dataset`` and write its results to ``out``. Resumable: an
    interrupted run continues where it stopped. A query that cannot be answered is in
    ``failed``, never raised. ``log``: where the generator's summary lines go."""
    refuse_reimported_script()
    from ..adapters import make_method, method_entry, resolve_mode, run_method
    from ..adapters.generator import generate_models
    from ..adapters.queries import GENERATED_MODEL
    from ..bop.reader import BopDataset

    config = config or PredictConfig()
    say = log or (lambda line: None)
    entry = method_entry(method)
    mode = config.mode or (GENERATED_MODEL if config.generator_cmd and GENERATED_MODEL in entry.modes else None)
    mode = resolve_mode(method, mode)
    if (mode == GENERATED_MODEL) != bool(config.generator_cmd):
        raise PoseforgeError("a generator command goes with the generated-model mode (and that mode needs one)")
    ds = BopDataset(dataset, split=config.split)
    options = dict(config.options)
    if method == "command":  # an external method is told what its queries hold
        options["query_mode"] = mode
    adapter = make_method(method, **options)
    generated, gen_failures = None, []
    if mode == GENERATED_MODEL:
        assert config.generator_cmd is not None
        cache = Path(config.generator_cache) if config.generator_cache else Path(str(out) + ".generated")
        generated, gen_failures = generate_models(ds, config.generator_cmd, cache, config.generator_timeout_s)
        say(f"generated models: {len(generated)} ready in {cache}" + (f"; {len(gen_failures)} failed" if gen_failures else ""))
    # default row name: the method's, with the mode when it is not the method's usual one
    name = config.name or (adapter.name if mode == entry.modes[0] else f"{adapter.name} ({mode})")
    results = run_method(ds, adapter, out, method_name=name, mode=mode, generated_models=generated)
    return PredictResult(Path(out), name, mode, results, list(getattr(adapter, "failures", [])), gen_failures)
