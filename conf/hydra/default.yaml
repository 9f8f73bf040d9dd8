# .hydra/ (the run's config) is written by the entry points once their checks pass (mononerf/run_config.py)
output_subdir: null
run:
  dir: ${paths.log_dir}/${task_name}/${run_name}
sweep:
  dir: ${paths.log_dir}/${task_name}/multirun/${sweep_name}
  subdir: ${hydra:job.override_dirname}
job:
  chdir: false
  config:
    # job folders of a sweep are named from their overrides, e.g. model.calibration-False_model.num_planes-32
    # (Hydra turns every '=' into kv_sep). Left out: keys that do not change the result (device, eval
    # tasks, resuming) and path-valued keys, whose '/' would nest folders. seed stays in the name.
    override_dirname:
      kv_sep: "-"
      item_sep: "_"
      exclude_keys:
        - sweep
        - sweep_name
        - run_name
        - ckpt_path
        - eval_tasks
        - trainer
        - data.root
        - data.frames_root
        - data.cameras_root
        - data.depth_root
        - paths.root_dir
        - paths.data_dir
        - paths.log_dir
        - paths.output_dir
