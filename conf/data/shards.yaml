# Training clips packed into LitData shards by
#   python -m datamodules.convert --from re10k|scannet --root <dataset> --to <shards>
# (datamodules/shards.py). The clip options (clip_length, interval, ratio, splits) were fixed when
# converting (<root>/meta.json); evaluation reads the dataset folders (eval.py data=re10k ...).
_target_: datamodules.shards.ShardDataModule
root: ${paths.data_dir}/shards
image_size: [256, 256]   # [H, W]
resize: squash           # squash | crop
mirror: true             # train loader: each clip mirrored left to right with probability 1/2 (README: measured)
colour_jitter: false     # train loader: the encoders see colour-jittered frames with probability 1/2
batch_size: 4
eval_batch_size: 1
num_workers: 8
seed: 0                  # shuffle order
