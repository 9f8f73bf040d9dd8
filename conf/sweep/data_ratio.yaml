# @package _global_
# Ablation: fraction of training sequences kept (data.ratio). `python train.py sweep=data_ratio`.
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      data.ratio: 0.2,0.4,0.6,0.8,1.0
sweep_name: data_ratio   # fixed, so re-running the command skips finished jobs and resumes the rest
ckpt_path: last
eval_tasks: [depth, pose, nvs]
