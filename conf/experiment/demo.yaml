# @package _global_
# The CPU demo of `make demo`: the embedded synthetic rooms at 64x64 (squashed from the generated
# 128x128 frames), 8 planes, 2 decoder scales, 1500 steps in 10 short epochs with the paper's
# schedule shape (lr halved after epochs 4, 6 and 8), then depth, pose and NVS evaluation on the
# held-out test scenes. The time it takes on 2 CPU cores: README, Results.
run_name: demo
ckpt_path: last          # re-running `make demo` finishes an interrupted run instead of restarting
data:
  image_size: [64, 64]
  batch_size: 4
  num_workers: 2
model:
  num_planes: 8
  num_scales: 2
optim:
  optimizer:
    lr: 3.0e-4
trainer:
  max_epochs: 10
  limit_train_batches: 150
  limit_val_batches: 20
callbacks:
  checkpoint:
    every_n_train_steps: 250
  image_grid:
    every_n_steps: 250
eval_tasks: [depth, pose, nvs]
