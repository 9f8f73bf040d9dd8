# ScanNet SensReader export: <root>/<scene>/{color,depth,pose,intrinsic}/. See docs/datasets.md.
_target_: datamodules.datamodule.VideoDataModule
kind: scannet
root: ${paths.data_dir}/scannet
split_files:             # one scene per line, or one frame per line as <scene>/color/<i>.jpg (P2Net's test list);
                         # a split without a file is a seeded split of the other scenes
  train: null
  val: null
  test: null
val_fraction: 0.1
test_fraction: 0.1
image_size: [256, 256]
resize: squash
depth_size: native       # evaluate depth at the GT resolution (640x480)
load_depth: true
clip_length: 3
interval: 5              # exported frames between clip frames
ratio: 1.0
mirror: true             # train loader: each clip mirrored left to right with probability 1/2 (README: measured)
colour_jitter: false     # train loader: the encoders see colour-jittered frames with probability 1/2
task: train
val_task: train
pose_clip_length: 30
pose_max_sequences: null
pose_clips_per_sequence: null
nvs_gap: 5
nvs_stride: 1
nvs_pair_list: null      # text list "scene src_frame tgt_frame" per line
depth_stride: 1
depth_units: 1000.0      # depth PNG value per metre
fps: 30.0                # frame index -> timestamp
batch_size: 4
eval_batch_size: 1
num_workers: 8
seed: 0
