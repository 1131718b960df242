# The thesis' evaluation set (Tables 5.1 and 5.2, Figure 5.2) on the synthetic scenes.
#
#   stereotrack sweep sweeps/thesis.yaml --out runs/sweeps/thesis            # local Ray, all cores
#   stereotrack sweep sweeps/thesis.yaml --ray HEAD:6379 --out /shared/thesis  # a cluster
#   stereotrack sweep sweeps/thesis.yaml --study table-5.1 --set frames=10 --set seed=0  # quick pass
#
# SAM2 on a GPU cluster: change the tracker line below to `tracker: sam2`. Runs then ask Ray for one
# GPU each (resources.gpus: auto) and pick cuda (device: auto); everything else stays the same.
name: thesis
base:
  tracker: classical
  device: auto
  prompts: gt              # a box per object visible in the first frame (ids = ground-truth ids)
  refine: none
resources: {cpus: 1, gpus: auto, timeout_s: 3600, retries: 2}

studies:
  # Table 5.1: IoU / BIoU per test case at 720p and 1080p, 10 scored frames per case, 3 scene seeds;
  # the refinement axis also gives the depth error inside the masks per method.
  table-5.1:
    base: {frames: 30, eval.seg.frames: "every:3"}
    eval: [seg, depth, timing]
    grid:
      scenario: [apple, bottle, controller-dark, cup-dark, fruit-1, fruit-2, fruit-3]
      resolution: [1280x720, 1920x1080]
      refine: [none, thesis]
      seed: [0, 1, 2]
    tables:
      - {rows: [scenario], columns: [resolution], metrics: [iou, biou]}
      - {name: depth, rows: [scenario, refine], columns: [resolution], metrics: [depth_obj_mae_mm, depth_mae_mm]}

  # Table 5.2: FPS of the full pipeline, refinement x resolution x 1-3 tracked objects.
  table-5.2:
    base: {scenario: fruit-1, frames: 12, eval.timing.warmup: 2}
    eval: [timing]
    grid:
      resolution: [1280x720, 1920x1080]
      refine: [none, thesis, plane]
      objects: [1, 2, 3]
    table: {rows: [resolution, refine], columns: [objects], metrics: [fps, ms_depth, ms_track, ms_refine]}

  # Figure 5.2: depth error against ArUco markers by distance (6x6 60 mm and 7x7 150 mm), 720p and 1080p.
  figure-5.2:
    base: {scenario: aruco, frames: 40, depth: sgbm}
    eval: [aruco]
    grid:
      resolution: [1280x720, 1920x1080]
    runs:
      - {eval.aruco.dictionary: DICT_6X6_250, eval.aruco.marker_size_m: 0.06}
      - {eval.aruco.dictionary: DICT_7X7_250, eval.aruco.marker_size_m: 0.15}
    table: {rows: [eval.aruco.dictionary], columns: [resolution], metrics: [aruco_rmse_mm, aruco_points]}
