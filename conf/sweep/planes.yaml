# @package _global_
# Ablation: number of MPI planes. `python train.py sweep=planes` (no -m needed).
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.num_planes: 16,32,64
sweep_name: planes       # fixed, so re-running the command skips finished jobs and resumes the rest
ckpt_path: last
eval_tasks: [depth, pose, nvs]
