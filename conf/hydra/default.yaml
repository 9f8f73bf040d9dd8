run:
  dir: ${paths.log_dir}/${task_name}/${run_name}
sweep:
  dir: ${paths.log_dir}/${task_name}/multirun/${sweep_name}
  subdir: ${hydra:job.override_dirname}
job:
  chdir: false
  config:
    override_dirname:
      kv_sep: "-"
      item_sep: "_"
      exclude_keys: [sweep, seed, ckpt_path, trainer, data.root, hydra.launcher.n_jobs]
