# @package _global_
# The paper's RealEstate10K setting (paper_common.yaml) on one GPU:
# `python train.py experiment=paper_re10k data.root=/path/to/RealEstate10K`
defaults:
  - paper_common
  - override /data: re10k

run_name: paper_re10k
eval_tasks: [pose, nvs]   # RealEstate10K has no GT depth
