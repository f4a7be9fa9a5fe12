# Intel RealSense D415 — sensor profile for poseforge's depth models
# (pipeline/sensors/profile.py documents the schema; copy this file to describe a D435,
# an L515-like or a Kinect-like sensor).
#
# Frames: every pose is given in the *depth* frame = the left IR camera, OpenCV axes
# (x right, y down, z forward), metres. The IR pair is rectified (same K, no rotation).
# Sources are named per value: [DS] = Intel RealSense D400 Series Product Family
# Datasheet ("D415" columns); [SAPIEN] = SAPIEN's StereoDepthSensor D415 preset;
# [issue] = poseforge issue 5, which fixes the value; [model] = a modelling choice of
# poseforge, explained in the comment (no vendor figure). Unit-specific calibration values
# (focal lengths, principal points, extrinsics) differ by a few percent between units:
# put your unit's `rs-enumerate-devices -c` values in a copy of this file.
schema_version: 1
name: Intel RealSense D415

rgb:                       # colour camera (the frame depth is registered into)
  width: 1920              # [DS] RGB sensor active pixels 1920x1080
  height: 1080
  fx: 1380.0               # [issue] 1380; [DS] RGB FOV 69.4° x 42.5° → 960 / tan(34.7°) ≈ 1386
  fy: 1380.0
  cx: 960.0                # [issue] principal point at the image centre (ideal pinhole)
  cy: 540.0
  # Pose of the colour camera in the depth frame. [model] 15 mm along +x, no rotation: the
  # order of the depth→colour extrinsics D4xx units report (rs-enumerate-devices -c); the
  # exact value is unit-specific. It makes the registered depth show the small holes beside
  # objects that real aligned D415 depth has.
  translation_m: [0.015, 0.0, 0.0]
  rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]

ir:                        # the two IR imagers (left = depth camera)
  width: 1280              # [DS] depth resolution up to 1280x720
  height: 720
  fx: 920.0                # [issue] 920; [DS] imager FOV 69.4° x 42.5° → 640 / tan(34.7°) ≈ 923
  fy: 920.0                #   (the datasheet's depth FOV, 65° x 40°, is narrower: the left band
  cx: 640.0                #   the disparity search cannot cover has no depth)
  cy: 360.0
  baseline_m: 0.055        # [DS] baseline 55 mm; [SAPIEN] puts the IR cameras 54.5 mm apart
  # right IR camera = +baseline along x of the left one (rectified pair, identity rotation)

projector:
  # [DS] the projector sits between the two imagers; [model] at the midpoint
  translation_m: [0.0275, 0.0, 0.0]
  # [DS] projector FOV 67° x 41°. [model] fx = fy = 880 over 1280x720 (72° x 44°), a little wider
  # than the IR FOV so the pattern covers both IR views down to the minimum depth.
  width: 1280
  height: 720
  fx: 880.0
  fy: 880.0
  cx: 640.0
  cy: 360.0
  pattern:                 # pseudo-random dot pattern made by pipeline/sensors/pattern.py
    seed: 415              # [model] fixed: the same pattern for every frame, as a real unit
    dots_per_kilopixel: 60 # [model] ≈ 3 dots per 7x7 window at full IR resolution (≈ 5 per 9x9 at half)
    dot_sigma_px: 1.2      # [model] Gaussian dot radius in pattern pixels (0.8 aliased at 640x360)
    background: 0.02       # [model] stray light between dots (fraction of a dot's peak)

depth:
  disparity_search_px: 128   # [issue] 128 px at 1280x720 (the D4's default disparity range)
                             #   → min depth fx·B/128 ≈ 0.395 m
  max_depth_m: 10.0          # [issue] 10 m ([DS] "ideal range" upper end)
  sigma_disparity_px: 0.08   # [issue] 0.08 px, the order of the subpixel RMS Intel reports for
                             #   the D4xx family on well-textured targets
  subpixel_px: 0.03125       # [issue] 1/32 px disparity quantization (5 sub-pixel bits)
  unit_m: 0.001              # [issue] Z16 output in 1 mm units (librealsense depth scale 0.001)
  registered_to: rgb         # [issue] aligned to the colour camera, as rs2::align does

parametric:                  # fast numpy model (pipeline/sensors/parametric.py)
  grazing_angle_deg: 80.0    # [model] no depth where the left-IR ray meets the surface at more
                             #   than 80° from its normal (too little texture/return to match)
  edge_fattening_px: 0.5     # [model] foreground spreads ≈ half a pixel over the background
                             #   (window-based matching straddles the edge)
  flying_pixel_fraction: 0.2 # [model] share of edge pixels that take a depth between
                             #   foreground and background (mixed matching costs)
  depth_jump_m: 0.02         # [model] neighbour depth difference that counts as an edge

active_stereo:               # Blender IR renders + OpenCV SGM (pipeline/sensors/active_stereo.py)
  ir_scale: 0.5              # [DS] the D415 also streams 640x360 depth: render the IR pair there
  samples: 8                 # [model] Cycles samples of each IR render (sensor noise is added after)
  projector_power_w: 30.0    # [model] Blender watts at 1 m from the scene target; the planner
                             #   scales it by distance² (a fixed auto-exposure)
  ambient_scale: 0.1         # [model] scene lights dimmed to 10 %: the planner's lights expose the
                             #   RGB image; at 0.3 they drown the dots on a lit table (5 % valid
                             #   at 3 W, 91 % at 40 W with 19 % clipped), at 0.1 94 % valid
  ir_noise:
    speckle_sigma: 0.08      # [model] multiplicative speckle, relative std of a pixel's intensity
    thermal_sigma: 0.01      # [model] additive read/thermal noise, fraction of full scale
    bits: 8                  # [DS] the Y8 IR stream is 8-bit
  sgbm:                      # cv2.StereoSGBM_create parameters
    block_size: 9            # [model] 9x9 windows: best RMS on the pattern at 640x360 (7 and 9 tried)
    p1_per_pixel: 8          # P1 = p1_per_pixel · block_size²  (OpenCV's recommended 8)
    p2_per_pixel: 32         # P2 = p2_per_pixel · block_size²  (OpenCV's recommended 32)
    uniqueness_ratio: 10
    speckle_window_size: 100
    speckle_range: 2
    disp12_max_diff: 1       # left-right consistency check in pixels
    pre_filter_cap: 63
    mode: SGBM_3WAY
  subpixel_refine:           # [model] Gauss-Newton alignment after SGBM (removes its ≈ 0.1 px
    window: 11               #   pixel-locking bias); window in px, 0 iterations = off
    iterations: 2
