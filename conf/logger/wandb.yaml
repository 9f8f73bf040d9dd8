# Offline Weights & Biases run under ${paths.output_dir}/wandb; upload later with `wandb sync`.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  offline: true
  project: mononerf
  name: ${run_name}
  log_model: false
