"""Planning: seeds and a catalog in, plain-data scene specs out (no bpy here).

Frame keys and raw frame folders: :mod:`pipeline.scene.frame_key`; farthest-point sampling:
:mod:`pipeline.core.sampling`; silhouettes: :mod:`pipeline.geometry.silhouette` (below planning and
annotation both).

* :mod:`.cameras` — the per-object camera ring (500 candidates, 20 kept views).
* :mod:`.occlusion` — occluders placed until a target visible fraction is measured.
* :mod:`.lighting` — random area / point / sun lights with an exposure bound.
* :mod:`.materials` — CC-Textures-like procedural PBR presets (the executor's contract).
* :mod:`.recipe_schema` — both recipes typed (:class:`BenchmarkRecipe`,
  :class:`DRRecipe`): every key, its unit and accepted values, once; the values are the
  shipped YAML's.
* :mod:`.recipe` — what both recipes share: templates (one's own over the shipped one)
  and overrides, seeded generators, intrinsics, sensor passes.
* :mod:`.plan` — :class:`RecipePlan` and its typed metadata: what both recipes return
  and the writers read.
* :mod:`.benchmark` — :func:`plan_benchmark`: the ObjaversePose benchmark protocol.
* :mod:`.placement` — stable resting poses on the floor, non-overlapping positions.
* :mod:`.dr` — :func:`plan_dr`: domain-randomized fine-tuning sets (OnePoseViaGen recipe).
"""
