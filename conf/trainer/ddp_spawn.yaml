# Two CPU processes on one machine: for checking distributed code paths without GPUs.
defaults:
  - default
accelerator: cpu
devices: 2
strategy: ddp_spawn
