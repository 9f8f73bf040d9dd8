# Procedural rooms written by `python -m datamodules.synthetic` in the RealEstate10K layout
# (train/ val/ test/ camera files, frames/, depth/), read by the RealEstate10K reader.
defaults:
  - re10k
  - _self_

root: ${paths.root_dir}/data/synthetic
image_size: [128, 128]
batch_size: 4
num_workers: 2
