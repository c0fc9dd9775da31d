"""The training tests' configs import this next to the plugin (``custom_imports``).

The three mmengine fixes it used to carry (CPU ``init_dist``, CPU DDP ``device_ids``, and
checkpoints loaded in a fresh process) now live in ``t2r_plugin.compat`` and are applied on
``import t2r_plugin``; this module only makes sure they are applied.
"""
from t2r_plugin import compat

compat.patch_mmengine_cpu_dist_init()
compat.patch_mmengine_cpu_ddp()
