# @package _global_
# A few steps on tiny images: checks that a configuration composes and runs end to end.
data:
  image_size: [64, 64]
  batch_size: 2
  num_workers: 0
model:
  num_planes: 4
  num_scales: 2
trainer:
  max_steps: 2
  max_epochs: 1
  limit_val_batches: 1
  log_every_n_steps: 1
callbacks:
  checkpoint:
    every_n_train_steps: 1
  image_grid:
    every_n_steps: 1
