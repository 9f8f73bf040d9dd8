root_dir: ${launch_dir:}   # the folder the command runs in (resolver registered by the mononerf package)
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/outputs
output_dir: ${hydra:runtime.output_dir}
