# Single-image depth (mononerf/evaluation/depth.py): Eigen metrics, per-image median scaling.
name: depth
data:                    # VideoDataModule arguments of this task
  task: depth            # single frames that have GT depth
  depth_size: native     # GT at its file resolution; predictions are resized to it
  load_depth: true
depth_source: rendered   # rendered: D̂_s (MPI rendered at the source pose) | monocular: depth head
min_depth: 0.1           # valid GT range (metres), also the clamp of scaled predictions
max_depth: 10.0
median_scaling: true     # false: metric-scale evaluation
crop: auto               # auto: NYU Eigen crop [45, 471, 41, 601] on NYU, none elsewhere | [top, bottom, left, right] | null
