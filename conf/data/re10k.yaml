# RealEstate10K: <cameras_root>/<split>/<seq>.txt, <frames_root>/<split>/<seq>/<timestamp>.png|jpg,
# optional GT depth <depth_root>/<split>/<seq>/<timestamp>.png (uint16 mm). See docs/datasets.md.
_target_: datamodules.datamodule.VideoDataModule
kind: re10k
root: ${paths.data_dir}/re10k
frames_root: null        # default <root>/frames (SynSin layout); VideoAE layout: <dir>/dataset
cameras_root: null       # default <root>; VideoAE layout: <dir>/RealEstate10K
depth_root: null         # default <root>/depth
train_split: train
val_split: val           # without this folder, val_fraction of the train sequences is held out
test_split: test
val_fraction: 0.05
image_size: [256, 256]   # [H, W]
resize: squash           # squash | crop (centre crop to W/H, then resize)
depth_size: working      # working (nearest-resized to image_size) | native (GT file resolution)
load_depth: true
clip_length: 3
interval: 5              # listed frames between clip frames (~0.167 s at 30 fps)
ratio: 1.0               # seeded fraction of training sequences kept
mirror: true             # train loader: each clip mirrored left to right with probability 1/2 (README: measured)
colour_jitter: false     # train loader: the encoders see colour-jittered frames with probability 1/2
task: train              # test loader samples: train | depth | pose | nvs
val_task: train
pose_clip_length: 30
pose_max_sequences: null
pose_clips_per_sequence: null
nvs_gap: 5
nvs_stride: 1
nvs_pair_list: null      # MINE JSON-lines or SynSin text pair list (replaces nvs_gap / nvs_stride)
nvs_target_key: tgt_img_obj_5_frames
depth_stride: 1
depth_units: 1000.0      # GT depth PNG value per metre (1000: millimetres)
batch_size: 4
eval_batch_size: 1
num_workers: 8
seed: 0                  # splits and ratio; fixed so that they do not move with the training seed
