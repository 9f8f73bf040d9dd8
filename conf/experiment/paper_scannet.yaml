# @package _global_
# The paper's ScanNet setting (depth evaluated on the test split, median scaling).
# `python train.py experiment=paper_scannet data.root=/path/to/scannet_export`
defaults:
  - override /data: scannet
  - override /trainer: gpu

run_name: paper_scannet
data:
  image_size: [256, 256]
  batch_size: 4
  num_workers: 8
model:
  num_planes: 64
optim:
  optimizer:
    lr: 1.0e-4
  scheduler:
    milestones: [4, 6, 8]
    gamma: 0.5
trainer:
  max_epochs: 10
  limit_val_batches: 200
callbacks:
  checkpoint:
    every_n_train_steps: 5000
  image_grid:
    every_n_steps: 1000
eval_tasks: [depth]
