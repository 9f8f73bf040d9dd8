# SLURM launcher, one GPU per job:
#   python train.py -m sweep=<name> trainer=gpu hydra/launcher=slurm hydra.launcher.partition=<partition>
# Extends `submitit_slurm` of hydra-submitit-launcher (the `slurm` extra, `pip install -e '.[slurm]'`);
# without that plugin this config does not compose. A job that reaches its time limit is resubmitted
# (up to max_num_timeout times) into the same folder and resumes from its last.ckpt when ckpt_path=last,
# which the sweep configs set (add ckpt_path=last to other multiruns); a finished job is skipped.
defaults:
  - submitit_slurm

timeout_min: 1440
gpus_per_node: 1
tasks_per_node: 1
cpus_per_task: 8
mem_gb: 64
max_num_timeout: 3
signal_delay_s: 120
partition: null
account: null
