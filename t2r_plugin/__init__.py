"""t2r-plugin: Talk2Radar for MMDetection3D.

Importing the package checks the pinned OpenMMLab stack, applies the compatibility fixes in
:mod:`t2r_plugin.compat` and registers every module of the plugin into mmdet3d's registries,
so configs only need ``custom_imports = dict(imports=['t2r_plugin'])``.
"""
__version__ = '0.1.0'

from t2r_plugin import compat as _compat

_compat.apply_all()

from t2r_plugin import datasets, evaluation, models, visualization  # noqa: E402,F401

__all__ = ['__version__', 'datasets', 'evaluation', 'models', 'visualization']
