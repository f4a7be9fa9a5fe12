"""The floor every other part of ``pipeline`` stands on: the one pose convention
(:mod:`.frames`), symmetry labels (:mod:`.symmetry`), user-facing errors (:mod:`.errors`),
atomic file writing (:mod:`.io_utils`), the registry of extension points
(:mod:`.registry`), shipped files (:mod:`.resources`), point sampling (:mod:`.sampling`),
and the launchers of child processes (:mod:`.blender_jobs`, :mod:`.subprocess_jsonl`).

Nothing here imports another ``pipeline`` package.
"""
