# NYU Depth v2, evaluation only (task=depth on the test loader). root is the labeled .mat
# (with split_files.test = splits.mat, 654 test frames) or a folder of rgb/ + depth/ PNG pairs.
_target_: datamodules.datamodule.VideoDataModule
kind: nyu
root: ${paths.data_dir}/nyu/nyu_depth_v2_labeled.mat
split_files:
  test: ${paths.data_dir}/nyu/splits.mat
test_split: test         # test (testNdxs) or train (trainNdxs)
image_size: [256, 256]
resize: squash
depth_size: native       # GT at 480x640; evaluation resizes predictions to it
task: depth
depth_stride: 1
depth_units: 1000.0      # PNG layout only: depth value per metre
eval_batch_size: 1
num_workers: 4
seed: 0
