# @package _global_
# The paper's RealEstate10K setting: 256x256, 64 planes, batch 4, Adam 1e-4 halved at epochs 4, 6, 8,
# 10 epochs, on one GPU. `python train.py experiment=paper_re10k data.root=/path/to/RealEstate10K`
defaults:
  - override /data: re10k
  - override /trainer: gpu

run_name: paper_re10k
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
eval_tasks: [pose, nvs]
