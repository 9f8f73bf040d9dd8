_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: cpu
devices: 1
precision: 32-true
max_epochs: 10
max_steps: -1
limit_train_batches: 1.0
limit_val_batches: 1.0
val_check_interval: 1.0
log_every_n_steps: 10
gradient_clip_val: 10.0
num_sanity_val_steps: 0
deterministic: false
plugins:                 # checkpoints written to a temporary file next to the target, then renamed
  - _target_: mononerf.lit.checkpoint_io.AtomicCheckpointIO
