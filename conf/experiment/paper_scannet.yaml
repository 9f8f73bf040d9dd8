# @package _global_
# The paper's ScanNet setting (paper_common.yaml); depth evaluated on the test split with median scaling.
# `python train.py experiment=paper_scannet data.root=/path/to/scannet_export`
defaults:
  - paper_common
  - override /data: scannet

run_name: paper_scannet
eval_tasks: [depth]
