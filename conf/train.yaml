# Root config of `python train.py`. Every group below can be swapped on the command line,
# e.g. `python train.py data=scannet data.root=/data/scannet experiment=paper_scannet`.
defaults:
  - _self_
  - data: synthetic
  - model: mononerf
  - loss: default
  - optim: adam
  - trainer: default
  - callbacks: default
  - logger: csv
  - paths: default
  - hydra: default
  - experiment: null
  - sweep: null
  - debug: null

task_name: train
# run folder name under ${paths.log_dir}/${task_name}/; fixed names make `ckpt_path=last` resume that run.
# Default: slurm-<job id> under SLURM, torchrun-<rdzv id> under torchrun (the same for every rank and
# after a requeue), else the start time (mononerf/launch.py)
run_name: ${run_id:${paths.log_dir}/${task_name},${ckpt_path}}
# folder of a multirun under ${paths.log_dir}/${task_name}/multirun/
sweep_name: ${now:%Y-%m-%d_%H-%M-%S}
seed: 0
# null: fresh start; "last": resume this run folder's last.ckpt (or, with the default timestamped
# run_name, the most recent run of this task); or a path to a checkpoint
ckpt_path: null
# evaluation tasks run on the test split after training (depth, pose, nvs); results.json per task
eval_tasks: []
