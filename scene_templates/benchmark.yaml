# The ObjaversePose benchmark recipe: every default of `poseforge render benchmark`.
# Read by pipeline.planning.benchmark.load_template; CLI flags override single keys
# (--views → views.n_views, --candidates → views.n_candidates, --visibility →
# visibility.levels, --resolution → camera.resolution, --samples → render.samples,
# --seed → seed, --split → records.split, --require-reviewed → records.require_reviewed,
# --depth → output.depth_model). Lengths in metres, angles in degrees.
protocol: objaversepose-benchmark
template_version: 1
seed: 0                      # every random draw derives from (seed, obj_id, view, level)
split: test                  # BOP split folder

records:                     # which catalog records are rendered as targets
  split: test                # test (held-out, the open-set benchmark) | train | all
  require_reviewed: false    # true: refuse models whose frame or symmetry provenance is
                             # still auto (--require-reviewed)

camera:
  resolution: [640, 480]     # width, height in pixels
  hfov_deg: 60.0             # horizontal field of view; fx = fy = (w / 2) / tan(hfov / 2)
  fx: null                   # explicit intrinsics win over hfov_deg when given
  fy: null
  cx: null                   # null: image centre, (w - 1) / 2 (pixel centres at integers)
  cy: null
  clip_start: 0.01
  clip_end: 100.0

views:
  n_candidates: 500          # uniform by area over the upper hemisphere of the object
  n_views: 20                # kept by farthest-point selection
  elevation_band: [15.0, 75.0]   # kept views avoid glancing and top-down angles
  fill: 0.6                  # the object's bounding sphere spans this share of the
                             # shorter image side (sets the camera distance)
  min_distance_m: 0.5        # ... but cameras never come nearer: a D415 measures nothing
                             # closer than f·B/128 = 0.40 m at 1280x720 (Intel: Min-Z ~0.45 m)

visibility:
  levels: [1.0, 0.75, 0.5, 0.25]   # visible fraction per rendering of a view (BOP definition)
  tolerance: 0.05            # |measured - target| allowed; beyond it the frame is flagged
  max_attempts: 6            # occluder placements (shapes / sizes) tried per frame: on the
                             # support first, the last two floating on the line of sight

occluders:                   # one per occluded frame, like a neighbouring object (clutter)
  shapes: [catalog, box, cylinder]   # catalog = another object of the catalog, own textures
  shape_weights: [0.6, 0.2, 0.2]
  size_factor: [0.5, 1.0]    # size in target bounding diameters; a catalog object keeps its
                             # natural size inside this band
  max_size_factor: 2.2       # bounding diameter cap (only the last-resort box exceeds it)
  aspect: [0.5, 1.0]         # a primitive's depth / width: blocks and cans, not slabs
  height_factor: [0.8, 1.3]  # a standing primitive's height in target heights
  growth: 1.3                # size factor after a placement that hid too little
  gap_factor: 0.1            # clearance to the target's bounding sphere, in radii
  camera_clearance: 0.3      # a standing occluder keeps this share of the horizontal camera
                             # distance short of the camera's foot point (floating: of the
                             # camera distance from the camera)
  catalog_pool: 4            # other catalog objects available as occluders per target
  materials: [wood, metal, fabric, tiles, concrete, marble, paper]   # textured presets

support:
  extent_radii: 24.0         # side of the square support, in target bounding radii
  min_extent: 0.5            # ... but at least this many metres
  thickness: 0.02
  materials: [wood, tiles, concrete, marble, fabric, metal, paper, plastic]

lights:                      # see pipeline/planning/lighting.py (units and exposure bound)
  kinds: [area, point, sun]
  kind_weights: [0.5, 0.3, 0.2]
  n_fill: [0, 2]             # extra lights besides the key, inclusive range
  temperature_K: [2700.0, 7500.0]
  key_value: [0.3, 0.55]     # white-diffuse linear pixel value of the key at the centre
  fill_share: [0.1, 0.4]     # each fill light as a share of the key
  world_value: [0.03, 0.12]  # ambient white-diffuse value of the world background
  distance_radii: [5.0, 10.0]
  key_azimuth_deg: 70.0      # key light within this azimuth of the camera (lit visible side)
  key_elevation_deg: [25.0, 75.0]
  max_value: 0.95            # upper bound of any white-diffuse point: never clips

render:
  engine: CYCLES
  samples: 16
  denoiser: OIDN             # or null
  max_bounces: 4
  exposure: 0.0
  device: auto               # auto (best GPU, else the CPU, said once) | cpu | optix | cuda | hip | oneapi | metal

passes: [rgb, depth, instance, amodal]

output:
  depth_model: parametric    # the protocol's RealSense D415 (parametric model of the
                             # shipped profile); ideal | parametric | active-stereo
  depth_profile: null        # sensor profile YAML (null: configs/sensors/d415.yaml)
  depth_scale_mm: 0.1        # BOP depth_scale: mm per uint16 unit (max 6.5535 m)
  rgb_format: png
