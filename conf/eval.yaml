# Root config of `python eval.py task=<depth|pose|nvs> ckpt_path=<ckpt> data=<dataset>`.
# Protocols and output files: docs/evaluation.md.
defaults:
  - _self_
  - data: synthetic
  - task: depth
  - paths: default
  - hydra: default

task_name: eval
# run folder ${paths.log_dir}/eval/<run_name>/ holding results.json, results.md, plots
run_name: ${task.name}_${now:%Y-%m-%d_%H-%M-%S}
sweep_name: ${now:%Y-%m-%d_%H-%M-%S}
ckpt_path: null          # MonoNeRFModule checkpoint to evaluate ...
image_size: null         # [H, W] to evaluate it at; null: the resolution it was trained at
predictions: null        # ... or a folder of saved predictions, evaluated without a model
export: false            # also write the model's predictions (the layout `predictions` reads)
export_dir: ${paths.output_dir}/predictions
device: auto             # auto (CUDA if available, else CPU) | cpu | cuda | cuda:N
limit_batches: null      # evaluate only the first N batches (smoke runs)
