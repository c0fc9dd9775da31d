"""Lazy imports: PEP 562 package attributes and the plugin's lazy registration (stdlib only).

``import t2r_plugin`` calls :func:`set_up_registration`, so that every plugin module is
registered into mmdet3d's registries before a config needs it:

* if ``mmdet3d.registry`` is already imported (the config / ``custom_imports`` case, or a
  script that imported mmdet3d first), :mod:`t2r_plugin.registration` is imported at once;
* otherwise ``t2r_plugin.registration`` is added to the lazy-import ``locations`` of mmdet3d's
  registries (and of mmengine's root ``MODELS``, where ``DCNTorch`` / ``DCNv2Torch`` live) as
  soon as those registries are created. mmengine imports a registry's locations on its first
  ``get`` / ``build``, which is how mmdet3d registers its own modules, so the first config
  built through them registers the plugin (and applies :mod:`t2r_plugin.compat`).

This lives apart from :mod:`t2r_plugin.registration` because importing that module registers
everything (torch, mmdet3d), while this one must stay light.
"""

import importlib
import importlib.abc
import sys
from typing import Callable, Dict, Iterable, List, Tuple

#: The module whose import registers every plugin module (see :mod:`t2r_plugin.registration`).
REGISTRATION_MODULE = 't2r_plugin.registration'

__all__ = ['REGISTRATION_MODULE', 'lazy_attributes', 'registration_pending', 'set_up_registration']


def lazy_attributes(package: str, exports: Dict[str, str]) -> Tuple[Callable, Callable]:
    """A PEP 562 ``(__getattr__, __dir__)`` pair importing ``exports`` on first access.

    Args:
        package: The package's ``__name__``.
        exports: Public name -> module that defines it (a name that is itself a module of the
            package maps to that module).

    Returns:
        The two functions, to be bound to ``__getattr__`` and ``__dir__`` of the package.
    """
    namespace = sys.modules[package].__dict__

    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f'module {package!r} has no attribute {name!r}')
        imported = importlib.import_module(module)
        value = imported if module == f'{package}.{name}' else getattr(imported, name)
        namespace[name] = value
        return value

    def __dir__() -> List[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__


# ------------------------------------------------------------------------ lazy registration


def _mmdet3d_registries(module) -> List:
    """The registries defined by ``mmdet3d.registry`` (scope ``mmdet3d``)."""
    registry_cls = sys.modules['mmengine.registry'].Registry
    return [
        reg
        for reg in vars(module).values()
        if isinstance(reg, registry_cls) and reg.scope == 'mmdet3d'
    ]


def _mmengine_registries(module) -> List:
    """Mmengine's root ``MODELS`` and ``RUNNERS``.

    ``MODELS`` holds mmcv's conv layers and ``DCNTorch`` / ``DCNv2Torch`` / ``DCNAuto``;
    ``RUNNERS`` ``Talk2RadarRunner``, which mmdet3d's tools look up before a scope is set.
    """
    return [module.MODELS, module.RUNNERS]


def _attach(registries: Iterable) -> None:
    """Name the registration module in the lazy-import locations of ``registries``.

    A registry that already imported its locations will not import them again, so then the
    registration happens at once.
    """
    late = False
    for reg in registries:
        if REGISTRATION_MODULE not in reg._locations:
            # a new list: mmengine's ``locations=[]`` default is shared between registries
            reg._locations = [*reg._locations, REGISTRATION_MODULE]
        late = late or reg._imported
    if late:
        importlib.import_module(REGISTRATION_MODULE)


class _CallbackLoader(importlib.abc.Loader):
    """Wraps a module's loader to call ``callback(module)`` once the module has executed."""

    def __init__(self, loader, callback: Callable) -> None:
        self._loader = loader
        self._callback = callback

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        module.__loader__ = self._loader  # leave no trace of the wrapper
        if module.__spec__ is not None:
            module.__spec__.loader = self._loader
        self._callback(module)

    def __getattr__(self, name: str):
        return getattr(self._loader, name)


class _PostImportHooks(importlib.abc.MetaPathFinder):
    """A ``sys.meta_path`` entry that runs a callback after a named module is imported."""

    def __init__(self) -> None:
        self.callbacks: Dict[str, Callable] = {}

    def find_spec(self, fullname, path=None, target=None):
        callback = self.callbacks.pop(fullname, None)
        if callback is None:
            return None
        for finder in list(sys.meta_path):
            find = getattr(finder, 'find_spec', None)
            if finder is self or find is None:
                continue
            spec = find(fullname, path, target)
            if spec is not None:
                break
        else:
            return None
        if spec.loader is not None and hasattr(spec.loader, 'exec_module'):
            spec.loader = _CallbackLoader(spec.loader, callback)
        return spec


_HOOKS = _PostImportHooks()


def _when_imported(name: str, callback: Callable) -> None:
    """Call ``callback(module)`` now if ``name`` is imported, else right after its import."""
    module = sys.modules.get(name)
    if module is not None:
        callback(module)
        return
    _HOOKS.callbacks[name] = callback
    if _HOOKS not in sys.meta_path:
        sys.meta_path.insert(0, _HOOKS)


def registration_pending() -> bool:
    """Whether the plugin's modules still wait for the first use of a registry."""
    return REGISTRATION_MODULE not in sys.modules


#: The module whose import makes the checkpoint allowlist necessary (mmengine's loader).
CHECKPOINT_MODULE = 'mmengine.runner.checkpoint'


def _allow_checkpoint_globals(module) -> None:
    """Allowlist the globals of mmengine checkpoints once mmengine can load checkpoints."""
    importlib.import_module('t2r_plugin.compat').allow_mmengine_checkpoint_globals()


def set_up_registration() -> None:
    """Register the plugin now if mmdet3d's registries exist, else on their first use.

    The checkpoint allowlist does not wait for a registry: it is applied as soon as
    ``mmengine.runner.checkpoint`` is imported (at once if it already is).
    """
    _when_imported(CHECKPOINT_MODULE, _allow_checkpoint_globals)
    if 'mmdet3d.registry' in sys.modules:
        importlib.import_module(REGISTRATION_MODULE)
        return
    _when_imported('mmengine.registry', lambda m: _attach(_mmengine_registries(m)))
    _when_imported('mmdet3d.registry', lambda m: _attach(_mmdet3d_registries(m)))
