"""The floor every other part of ``pipeline`` stands on: the one pose convention
(:mod:`.frames`), symmetry labels (:mod:`.symmetry`), user-facing errors (:mod:`.errors`),
atomic file writing (:mod:`.io_utils`), the registry of extension points
(:mod:`.registry`), shipped files (:mod:`.resources`), point sampling (:mod:`.sampling`),
the launchers of child processes (:mod:`.blender_jobs`, :mod:`.subprocess_jsonl`), and a
process's native threads and heap (:mod:`.threads`, :mod:`.memory`).

Nothing here imports another ``pipeline`` package.
"""
