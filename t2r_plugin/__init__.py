"""t2r-plugin: Talk2Radar for MMDetection3D.

Importing the package is light: it imports no torch, mmcv, mmengine, mmdet3d or transformers,
so the command line (``t2r --help``, ``t2r eval``, ``t2r synth``, ``t2r create-data``) starts
at once. Configs still load the plugin with one line,
``custom_imports = dict(imports=['t2r_plugin'])``, and every plugin module is registered into
mmdet3d's registries before a config needs it (at once if mmdet3d's registries exist, else
on their first use: :mod:`t2r_plugin.lazy`).

One fix does not wait for a registry: the checkpoint allowlist
(:func:`t2r_plugin.compat.allow_mmengine_checkpoint_globals`) is applied as soon as
``mmengine.runner.checkpoint`` is imported (at once if it already is), so that ``import
t2r_plugin`` followed by mmengine's ``load_checkpoint`` loads an ordinary mmengine checkpoint
under torch >= 2.6 (``weights_only=True``) without anything else being touched.

``import t2r_plugin.registration`` (or ``custom_imports = dict(imports=
['t2r_plugin.registration'])``) registers everything eagerly. Subpackages are imported on
first attribute access (``t2r_plugin.models``, ``t2r_plugin.datasets``, ...).
"""

from t2r_plugin.lazy import lazy_attributes, set_up_registration

__version__ = '0.1.0'

_SUBMODULES = frozenset(
    {
        'apis',
        'cli',
        'compat',
        'config_files',
        'datasets',
        'demo',
        'engine',
        'errors',
        'evaluation',
        'io',
        'lazy',
        'models',
        'registration',
        'testing',
        'visualization',
    }
)

__all__ = ['__version__']

__getattr__, __dir__ = lazy_attributes(
    __name__, {name: f'{__name__}.{name}' for name in _SUBMODULES}
)

set_up_registration()
