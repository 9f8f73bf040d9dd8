checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "step{step:07d}"       # no '=' so the path can be passed as a Hydra override
  auto_insert_metric_name: false
  save_last: true
  save_top_k: -1
  every_n_train_steps: 500
  save_on_train_epoch_end: true
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
image_grid:
  _target_: mononerf.lit.callbacks.ImageGridLogger
  every_n_steps: 200
  max_items: 4
final_checkpoint:    # last.ckpt holds the final step, also when it is not a multiple of every_n_train_steps
  _target_: mononerf.lit.callbacks.FinalCheckpoint
preemption:          # SIGTERM (cluster pre-emption) saves last.ckpt before exiting
  _target_: mononerf.lit.callbacks.PreemptionCheckpoint
rng_state:           # checkpoints carry the RNG states: a resumed run equals an uninterrupted one
  _target_: mononerf.lit.callbacks.RNGStateCheckpoint
