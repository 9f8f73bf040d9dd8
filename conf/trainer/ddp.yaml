defaults:
  - default
accelerator: gpu
devices: -1
strategy: ddp
precision: bf16-mixed
sync_batchnorm: true
