"""Planning: seeds and a catalog in, plain-data scene specs out (no bpy here).

Frame keys and raw frame folders: :mod:`pipeline.frame_key`; farthest-point sampling:
:mod:`pipeline.sampling`; silhouettes: :mod:`pipeline.silhouette` (below planning and
annotation both).

* :mod:`.cameras` — the per-object camera ring (500 candidates, 20 kept views).
* :mod:`.occlusion` — occluders placed until a target visible fraction is measured.
* :mod:`.lighting` — random area / point / sun lights with an exposure bound.
* :mod:`.materials` — CC-Textures-like procedural PBR presets (the executor's contract).
* :mod:`.recipe` — what both recipes share: templates and overrides, seeded generators,
  intrinsics, sensor passes, BOP's scene size.
* :mod:`.plan` — :class:`RecipePlan`: what both recipes return and the writers read.
* :mod:`.benchmark` — :func:`plan_benchmark`: the ObjaversePose benchmark protocol.
* :mod:`.placement` — stable resting poses on the floor, non-overlapping positions.
* :mod:`.dr` — :func:`plan_dr`: domain-randomized fine-tuning sets (OnePoseViaGen recipe).
"""
