# A small sweep (8 runs, a few minutes on two cores): 2 scenes x 2 refinements x 2 seeds.
name: demo
base:
  tracker: classical
  frames: 8           # the camera approaches 0.9 -> 0.3 m over the frames: fewer frames, bigger jumps
  resolution: 640x360
  prompts: gt          # a box per ground-truth object of the first frame
eval: [seg, depth, timing]
grid:
  scenario: [apple, bottle]
  refine: [none, plane]
  seed: [0, 1]
resources: {cpus: 1, timeout_s: 300, retries: 1}
table:
  rows: [scenario]
  columns: [refine]
  metrics: [iou, biou, depth_obj_mae_mm, fps]
