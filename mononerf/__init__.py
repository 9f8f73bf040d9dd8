"""MonoNeRF: a generalizable multiplane NeRF learnt from monocular video.

Importing the package registers the ``launch_dir`` config resolver (the working directory of the
command), which ``conf/paths/default.yaml`` uses: unlike ``hydra:runtime.cwd`` it resolves before
a multirun sweep has started its first job.
"""

import os

from omegaconf import OmegaConf

if not OmegaConf.has_resolver("launch_dir"):
    OmegaConf.register_new_resolver("launch_dir", os.getcwd)
