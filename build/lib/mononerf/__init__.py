"""MonoNeRF: a generalizable multiplane NeRF learnt from monocular video.

Importing the package registers two config resolvers: ``launch_dir`` (the working directory of the
command), which ``conf/paths/default.yaml`` uses: unlike ``hydra:runtime.cwd`` it resolves before
a multirun sweep has started its first job; and ``run_id`` (``mononerf.launch``), the default
``run_name``: the SLURM job id or torchrun rendezvous id when there is one, else the start time.
It also makes the C allocator keep freed memory mapped (``mononerf.allocator``).
"""

import os

from omegaconf import OmegaConf

from mononerf.allocator import keep_freed_memory
from mononerf.launch import run_id

keep_freed_memory()

if not OmegaConf.has_resolver("launch_dir"):
    OmegaConf.register_new_resolver("launch_dir", os.getcwd)
if not OmegaConf.has_resolver("run_id"):
    OmegaConf.register_new_resolver("run_id", run_id)
