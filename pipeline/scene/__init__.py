"""The scene as plain data, the contract across processes: a scene spec
(:mod:`.scene_spec`, what planning makes and Blender executes), the name of a frame
(:mod:`.frame_key`) and the raw passes a render leaves for annotation (:mod:`.raw_frame`).

Stands on :mod:`pipeline.core` only.
"""
