root_dir: ${hydra:runtime.cwd}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/outputs
output_dir: ${hydra:runtime.output_dir}
