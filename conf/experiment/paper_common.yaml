# @package _global_
# Settings shared by the paper's experiments: 256x256, 64 planes, batch 4, Adam 1e-4 halved at
# epochs 4, 6, 8, 10 epochs, one GPU in bf16. paper_re10k / paper_scannet add the dataset.
# The encoders start from scratch, as everywhere here; ImageNet weights (downloaded by torchvision):
# model.depth_encoder.pretrained=true model.pose_encoder.pretrained=true.
defaults:
  - override /trainer: gpu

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
