# Domain-randomized fine-tuning sets (the OnePoseViaGen recipe): every default of
# `poseforge render dr`. Read by pipeline.planning.dr.load_dr_template; CLI flags
# override single keys (--scenes → scenes_per_object, --views → views.n_views,
# --variants → variants.n, --pool → variants.pool, --distractors → distractors.n,
# --placement → placement.mode, --resolution → camera.resolution, --samples →
# render.samples, --seed → seed, --depth → output.depth_model); --variants-from,
# --distractors-from and --textures-from name external inputs. Lengths in metres,
# angles in degrees.
#
# Per novel object: scenes_per_object scenes, each holding the original object and
# variants.n texture variants of it drawn from a pool (4 targets, each its own BOP
# obj_id), distractors.n distractors (BOP models, catalog objects, target-sized
# primitives) dropped with rigid-body physics onto a floor inside four walls (CC-Textures
# sets or procedural materials), random lights per view, views.n_views cameras per
# scene: 400 x 100 = 40 000 images per object.
protocol: onepose-dr
template_version: 1
seed: 0                      # every draw derives from (seed, obj_id, scene index, view, purpose)
split: train_pbr             # BOP split folder (BOP's name for PBR training renders)
scenes_per_object: 400       # x views.n_views (100) = 40 000 images per object

camera:
  resolution: [640, 480]     # width, height in pixels
  hfov_deg: 60.0             # horizontal field of view; fx = fy = (w / 2) / tan(hfov / 2)
  fx: null                   # explicit intrinsics win over hfov_deg when given
  fy: null
  cx: null                   # null: image centre, (w - 1) / 2
  cy: null
  clip_start: 0.01
  clip_end: 100.0

variants:
  n: 3                       # variants per scene besides the original, drawn (seeded, per
                             # scene) from the object's pool; obj_id of variant v = obj_id +
                             # v * 10000 (any pool size; see pipeline.assets.variants)
  pool: 8                    # generated variants per object (without --variants-from)
  kinds: [baked, hsv, baked, palette, baked, tint]   # cycled over the generated pool:
                             # baked = a new procedural PBR texture (xatlas UVs, numpy bake:
                             # noise/stripes/checks + printed labels); hsv/palette/tint =
                             # pointwise recolourings of the original texture
  texture_size: 512          # baked texture side (pixels)
  min_difference: 0.15       # recolourings are redrawn until each variant's mean colour differs
                             # from every earlier one (original included) by this in some
                             # sRGB channel (at most 20 draws)
  tolerance: 0.02            # --variants-from: accepted shape error after alignment (symmetric
                             # p95 surface distance / diameter); worse files are rejected (report)

targets:
  spread: 1.6                # targets go into a disc of radius spread * sqrt(n) * mean footprint radius
  min_pose_probability: 0.05 # resting poses rarer than this (trimesh stable poses) are not used

distractors:
  n: 10                      # per scene
  bop_share: 1.0             # with --distractors-from: share of BOP models (own metric size)
  catalog_share: 0.5         # share of other catalog objects (the rest: BOP-like primitives);
                             # all primitives when the catalog holds no other object
  catalog_pool: 8            # other catalog objects drawn from per object (by seed)
  asset_material_share: 0.5  # catalog distractors keeping their own texture (else a procedural material)
  shapes: [box, cylinder, sphere]
  size_factor: [0.3, 0.7]    # primitive extents in target diameters (about the targets' size)
  spread: 2.0                # distractor disc radius, in target disc radii (grows when full)
  materials: [plastic, wood, metal, paper, fabric, concrete, marble, tiles]

placement:
  mode: physics              # physics: dropped with Blender rigid bodies (touching, stacking);
                             # separated: resting poses, footprint circles apart (no contact)
  gap_m: 0.005               # separated: clearance between footprint circles
  max_attempts: 200          # separated: positions tried per object before the disc grows by 10%
  rest_tol_m: 0.002          # physics check: lowest point this near the floor or another object
  penetration_tol_m: 0.001   # physics check: deepest allowed interpenetration
  rest_speed_m_s: 0.1        # physics check: still moving faster than this at the end = not
                             # settled (slower residual rolling is fine: the mesh check holds)
  max_target_spread: 2.5     # physics: the targets' bounding-sphere radius after settling, in
                             # target diameters, at most this (else re-dropped: targets that
                             # rolled apart would be small in every view)
  retries: 3                 # re-drops of a scene failing the check, then `separated`
  physics:                   # blender_addon/physics.py settings
    fps: 120
    substeps: 4
    solver_iterations: 30
    frames: 240              # at least 2 s of simulated time, then until all is still
    max_frames: 720          # ... or 6 s
    friction: 0.6
    restitution: 0.05
    linear_damping: 0.3
    angular_damping: 0.8     # high: Blender's Bullet has no rolling friction
    margin_m: 0.0005

views:
  n_views: 100               # camera poses per scene
  elevation_band: [20.0, 80.0]   # uniform by area on the shell between these elevations
  fill: [0.5, 0.9]           # the targets' bounding sphere spans this share of the shorter
                             # image side (drawn per view: sets the camera distance)
  min_distance_m: 0.5        # ... but never nearer (D415 minimum range, as the benchmark)
  look_jitter: 0.25          # look-at point jitter around the targets' centre, in their radii
  object_clearance_m: 0.05   # cameras stay this far outside every object's bounding sphere
  min_target_visib: 0.3      # keep views where every target is at least this visible (ray-cast
                             # at 1/visibility_downscale resolution), drawn from
  candidates_per_view: 2     # ... this many candidate cameras per kept view (min_target_visib 0: off)
  visibility_downscale: 8

support:
  extent_m: [6.0, 10.0]      # floor side (drawn per scene); at least the room (walls), else
                             # 4 x the farthest camera
  thickness: 0.02
  materials: [wood, tiles, concrete, marble, fabric, metal, paper, plastic]

room:                        # the background: four walls (BlenderProc-style room, open top)
  walls: true                # false: floor and world colour only
  margin: 1.15               # inner wall distance / farthest camera, light or object (horizontal)
  height_factor: 1.5         # wall height / highest camera
  thickness: 0.05
  materials: [concrete, tiles, wood, marble, fabric, paper, plastic, metal]   # one per scene

textures:                    # with --textures-from (CC-Textures / ambientCG sets)
  share: 1.0                 # floors and walls using a set (the rest: procedural presets)
  tile_m: [0.5, 2.0]         # metres one texture repeat covers (drawn per surface)

lights:                      # see pipeline/planning/lighting.py (units and exposure bound)
  kinds: [area, point]       # no sun: the walls would shade the targets from a low sun
  kind_weights: [0.6, 0.4]
  n_fill: [0, 3]             # extra lights besides the key, inclusive range
  temperature_K: [2500.0, 8000.0]
  key_value: [0.25, 0.6]     # white-diffuse linear pixel value of the key at the targets' centre
  fill_share: [0.1, 0.5]
  world_value: [0.02, 0.15]
  distance_radii: [4.0, 10.0]
  key_azimuth_deg: 90.0
  key_elevation_deg: [20.0, 80.0]
  max_value: 0.95

render:
  engine: CYCLES
  samples: 16
  denoiser: OIDN             # or null
  max_bounces: 4
  exposure: 0.0
  device: auto               # auto (best GPU, else the CPU, said once) | cpu | optix | cuda | hip | oneapi | metal

passes: [rgb, depth, instance, amodal]

output:
  depth_model: ideal         # ideal | parametric | active-stereo (pipeline.sensors)
  depth_profile: null        # sensor profile YAML for the non-ideal models
  depth_scale_mm: 0.1        # BOP depth_scale: mm per uint16 unit (max 6.5535 m)
  rgb_format: png
