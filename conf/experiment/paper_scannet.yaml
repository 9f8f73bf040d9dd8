# @package _global_
# The paper's ScanNet setting (paper_common.yaml); depth evaluated on the test split with median scaling.
# `python train.py experiment=paper_scannet data.root=/path/to/scannet_export`
# For the common 533-frame test list: data.split_files.test=/path/to/scannet_test_depth.txt (P2Net's).
defaults:
  - paper_common
  - override /data: scannet

run_name: paper_scannet
eval_tasks: [depth]
