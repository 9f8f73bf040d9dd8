# @package _global_
# Ablation: auto scale calibration losses on / off. `python train.py sweep=calibration`.
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.calibration: true,false
sweep_name: calibration  # fixed, so re-running the command skips finished jobs and resumes the rest
ckpt_path: last
eval_tasks: [depth, pose, nvs]
