csv:
  _target_: mononerf.lit.loggers.ResumableCSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: 0      # fixed, so a resumed run appends to the same metrics.csv
