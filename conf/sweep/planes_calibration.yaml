# @package _global_
# Ablation grid: number of planes x calibration on / off (6 jobs). `python train.py sweep=planes_calibration`.
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.num_planes: 16,32,64
      model.calibration: true,false
sweep_name: planes_calibration  # fixed, so re-running the command skips finished jobs and resumes the rest
ckpt_path: last
eval_tasks: [depth, pose, nvs]
