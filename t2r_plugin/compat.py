"""Small fixes for the two tested stacks (README "Installation"), applied at registration.

:func:`apply_all` runs once, from :mod:`t2r_plugin.registration` (a config's
``custom_imports``, the first use of a registry, ``import t2r_plugin.registration``). The
checkpoint allowlist does not wait for it: after ``import t2r_plugin`` it is applied as soon as
``mmengine.runner.checkpoint`` is imported (``t2r_plugin/__init__.py``), so mmengine's
``load_checkpoint`` works in a script that builds nothing through a registry.

Each fix is idempotent and tested in ``tests/foundation``:

* :func:`check_stack` turns a missing or mismatched stack into one clear line that names the
  package and the README command that fixes it.
* :func:`patch_spconv_cpu_stream`: spconv 2.3.8 asks ``torch.cuda.current_stream()`` for a CUDA
  stream in its backward ops, which fails on a CPU-only torch. On CPU the stream handle is
  unused, so 0 (the default stream) is returned when CUDA is unavailable.
* :func:`allow_mmengine_checkpoint_globals`: torch >= 2.6 loads checkpoints with
  ``weights_only=True``; mmengine 0.10.7 pickles a few numpy and mmengine objects (message hub
  history buffers, numpy scalars and arrays). Exactly those globals are allowlisted, so any
  other pickled global is still refused by torch. torch 2.1 (the ``openmmlab-2.1`` stack)
  cannot extend its weights-only loader and loads with ``weights_only=False`` by default: there
  :func:`load_weights_file` reads with an unpickler that enforces the same allowlist, and
  mmengine's local checkpoint loader is routed through it, so a checkpoint never runs code on
  either torch. :func:`load_weights_file` is the one way the plugin and its tests read a
  checkpoint.
* :func:`patch_mmengine_cpu_dist_init` and :func:`patch_mmengine_cpu_ddp`: mmengine's pytorch
  launcher and its DDP wrapper assume CUDA; on a CPU-only torch (gloo) they are made to skip
  the device selection (found by ``tests/training``).
"""

from __future__ import annotations

import _compat_pickle
import importlib
import pickle
import sys
from typing import Callable, Dict, List, Tuple

from t2r_plugin.errors import StackMismatchError

SETUP_HINT = 'run `make setup` (README, first command) in the t2r-plugin checkout'

#: package import name -> (distribution name, allowed version prefix or None)
REQUIRED_STACK: Dict[str, Tuple[str, str]] = {
    'torch': ('torch', '2.'),
    'mmengine': ('mmengine', '0.10.'),
    'mmcv': ('mmcv', '2.1.'),
    'mmdet': ('mmdet', '3.3.'),
    'mmdet3d': ('mmdet3d', '1.4.'),
}


def _stack_excepthook(prev: Callable) -> Callable:
    """An excepthook that prints a :class:`StackMismatchError` as one line, not a traceback."""

    def hook(exc_type, exc, tb):
        if isinstance(exc, StackMismatchError):
            print(f't2r-plugin: {exc}', file=sys.stderr)
        else:
            prev(exc_type, exc, tb)

    hook.t2r_stack_hook = True  # type: ignore[attr-defined]
    return hook


def check_stack() -> None:
    """Verify that every package of the pinned stack imports with a supported version.

    Raises:
        StackMismatchError: naming the first missing or mismatched package and how to fix it. The
            process' excepthook is set so that, uncaught, it prints as a single line.
    """
    problem = _find_stack_problem()
    if problem is None:
        return
    if not getattr(sys.excepthook, 't2r_stack_hook', False):
        sys.excepthook = _stack_excepthook(sys.excepthook)
    raise StackMismatchError(f'{problem}; {SETUP_HINT}')


def _find_stack_problem() -> str | None:
    for module, (dist, prefix) in REQUIRED_STACK.items():
        try:
            mod = importlib.import_module(module)
        except Exception as err:  # a broken install raises more than ImportError
            return f'{dist} is missing or broken ({type(err).__name__}: {err})'
        version = str(getattr(mod, '__version__', ''))
        if not version.startswith(prefix):
            return f'{dist} {version or "?"} is installed but {prefix}x is required'
    try:
        importlib.import_module('mmcv.ops')
        from mmcv.ops import Voxelization  # noqa: F401  (a compiled op)
    except Exception as err:
        return f'mmcv is installed without its compiled ops ({type(err).__name__}: {err})'
    return None


def patch_spconv_cpu_stream() -> bool:
    """Make spconv's ``get_current_stream`` return 0 when CUDA is unavailable.

    Returns:
        bool: True if spconv is installed and patched (or already was), False otherwise.
    """
    try:
        import spconv.pytorch.cppcore as cppcore
    except Exception:
        return False
    import torch

    original = cppcore.get_current_stream
    if getattr(original, 't2r_patched', False):
        return True

    def get_current_stream() -> int:
        if not torch.cuda.is_available():
            return 0
        return original()

    get_current_stream.t2r_patched = True  # type: ignore[attr-defined]
    # The function is imported by name into these modules, so each binding is replaced.
    for name in (
        'spconv.pytorch.cppcore',
        'spconv.pytorch.ops',
        'spconv.pytorch.hash',
        'spconv.pytorch.utils',
    ):
        try:
            mod = importlib.import_module(name)
        except Exception:
            continue
        if hasattr(mod, 'get_current_stream'):
            mod.get_current_stream = get_current_stream
    return True


#: The statistics methods ``HistoryBuffer.__init__`` registers.
DEFAULT_HISTORY_STATISTICS = ('min', 'max', 'current', 'mean')


def _history_buffer_statistic(obj: object, name: str) -> Callable:
    """A ``getattr`` that only resolves ``HistoryBuffer``'s registered statistics methods.

    mmengine pickles ``HistoryBuffer._statistics_methods`` (functions such as
    ``HistoryBuffer.min``) as ``getattr(HistoryBuffer, 'min')``. Allowlisting the real
    ``builtins.getattr`` would let a checkpoint fetch any attribute of any allowed object, so
    the pickle name ``builtins.getattr`` is bound to this narrow stand-in instead.
    """
    from mmengine.logging import HistoryBuffer

    # mmengine registers its default statistics only in HistoryBuffer.__init__, so a fresh
    # process (e.g. `tools/train.py --resume`) may load a checkpoint before any buffer exists.
    allowed = set(HistoryBuffer._statistics_methods) | set(DEFAULT_HISTORY_STATISTICS)
    method = getattr(HistoryBuffer, name, None) if obj is HistoryBuffer else None
    if name not in allowed or not callable(method):
        raise pickle.UnpicklingError(
            f'checkpoint asks for getattr({obj!r}, {name!r}); only the statistics methods of '
            'mmengine.logging.HistoryBuffer are allowed'
        )
    return method


def mmengine_checkpoint_globals() -> List[object]:
    """The pickled globals found in checkpoints written by mmengine 0.10.7's Runner.

    Found with ``torch.serialization.get_unsafe_globals_in_checkpoint`` on checkpoints saved by
    a real Runner (see ``tests/foundation/test_checkpoint.py``): the message hub keeps
    ``HistoryBuffer`` objects holding numpy arrays and their statistics methods, and meta info
    holds numpy scalars.
    """
    import numpy as np
    from mmengine.logging import HistoryBuffer

    multiarray = importlib.import_module('numpy._core.multiarray')
    globals_: List[object] = [
        HistoryBuffer,
        (_history_buffer_statistic, 'builtins.getattr'),
        multiarray._reconstruct,
        multiarray.scalar,
        np.ndarray,
        np.dtype,
    ]
    # Concrete dtype classes (numpy >= 1.25 pickles ``np.dtype`` instances by their class).
    for dtype_name in (
        'Float64DType',
        'Float32DType',
        'Int64DType',
        'Int32DType',
        'BoolDType',
        'UInt8DType',
    ):
        cls = getattr(np.dtypes, dtype_name, None)
        if cls is not None:
            globals_.append(cls)
    return globals_


def torch_has_safe_globals() -> bool:
    """Whether torch's weights-only loader takes extra globals (``add_safe_globals``, 2.4+).

    Where it does (the default stack, torch 2.13) ``torch.load`` is weights-only by default
    (2.6+) and the plugin uses torch's own loader; where it does not (torch 2.1) the plugin's
    unpickler (:func:`load_weights_file`) enforces the allowlist.
    """
    import torch

    return hasattr(torch.serialization, 'add_safe_globals')


def allow_mmengine_checkpoint_globals() -> None:
    """Allowlist :func:`mmengine_checkpoint_globals` for ``torch.load(weights_only=True)``.

    On a torch without ``add_safe_globals`` (2.1), mmengine's local checkpoint loader (the
    ``''`` scheme of ``CheckpointLoader``, which calls ``torch.load`` with ``weights_only=False``)
    is replaced by one that reads through :func:`load_weights_file` instead.
    """
    import torch

    if torch_has_safe_globals():
        torch.serialization.add_safe_globals(mmengine_checkpoint_globals())
    else:
        _route_mmengine_local_loader()


def _pickle_name(obj: object) -> str:
    return f'{obj.__module__}.{getattr(obj, "__qualname__", obj.__name__)}'


def _latin1_encode(text: str, encoding: str = 'latin1') -> bytes:
    """``_codecs.encode`` as pickle protocol 2 uses it for ``bytes`` (latin-1 only)."""
    if not isinstance(text, str) or encoding.lower().replace('-', '') not in ('latin1', 'latin_1'):
        raise pickle.UnpicklingError(
            f'Weights only load failed: _codecs.encode with encoding {encoding!r} (only latin1)'
        )
    return text.encode('latin1')


def _weights_only_globals() -> Dict[str, object]:
    """Pickle name -> object of what :func:`load_weights_file` resolves on torch < 2.4.

    torch's own weights-only set (its tensors, storages, rebuild functions and dtypes), every
    torch dtype, ``torch.device``, ``_codecs.encode`` for latin-1 only (what protocol 2 writes
    for ``bytes``; torch >= 2.4 allows it too) and :func:`mmengine_checkpoint_globals`, each
    numpy one under both its numpy 1 (``numpy.core``) and numpy 2 (``numpy._core``) module name,
    so files written on either numpy load on both.
    """
    import torch
    from torch import _weights_only_unpickler

    allowed: Dict[str, object] = dict(_weights_only_unpickler._get_allowed_globals())
    for value in vars(torch).values():
        if isinstance(value, torch.dtype):
            allowed[str(value)] = value
    allowed['torch.device'] = torch.device
    allowed['_codecs.encode'] = _latin1_encode  # bytes in protocol 2 (numpy array data)
    for entry in mmengine_checkpoint_globals():
        obj, name = entry if isinstance(entry, tuple) else (entry, _pickle_name(entry))
        allowed[name] = obj
        for old, new in (('numpy.core.', 'numpy._core.'), ('numpy._core.', 'numpy.core.')):
            if name.startswith(old):
                allowed[new + name[len(old) :]] = obj
    return allowed


class _OpcodeTable(dict):
    """The pure-Python unpickler's opcode table; a byte that is no opcode reads as torch says."""

    def __missing__(self, key: int):
        raise pickle.UnpicklingError(
            f'Weights only load failed: Unsupported operand {key} (not a pickle opcode)'
        )


class _WeightsUnpickler(pickle._Unpickler):
    """The unpickler :func:`load_weights_file` uses on torch < 2.4.

    It resolves only :func:`_weights_only_globals`, and, like torch's weights-only loader,
    BUILDs (sets the state of) only instances of the allowed classes: the allowed classes and
    functions themselves cannot be changed by a file. The pure-Python unpickler is used because
    its opcode table can be narrowed; a checkpoint's pickle is small (tensor data is read
    separately by ``torch.load``).
    """

    allowed: Dict[str, object] = {}
    dispatch = _OpcodeTable(pickle._Unpickler.dispatch)

    def find_class(self, module: str, name: str) -> object:
        if self.proto < 3 and self.fix_imports:  # Python 2 names (torch saves protocol 2)
            if (module, name) in _compat_pickle.NAME_MAPPING:
                module, name = _compat_pickle.NAME_MAPPING[(module, name)]
            elif module in _compat_pickle.IMPORT_MAPPING:
                module = _compat_pickle.IMPORT_MAPPING[module]
        full = f'{module}.{name}'
        if full in self.allowed:
            return self.allowed[full]
        # torch's wording, so that errors read (and are parsed) alike on every torch
        raise pickle.UnpicklingError(
            f'Weights only load failed: Unsupported global: GLOBAL {full} (not among the '
            'tensors, containers and mmengine objects t2r-plugin allowlists)'
        )

    def load_build(self) -> None:
        inst = self.stack[-2]  # the state is on top
        classes = tuple(v for v in self.allowed.values() if isinstance(v, type))
        if isinstance(inst, type) or not isinstance(inst, classes):
            raise pickle.UnpicklingError(
                f'Weights only load failed: BUILD of {type(inst).__name__} {inst!r:.80} '
                '(only instances of allowlisted classes get a state)'
            )
        super().load_build()

    dispatch[pickle.BUILD[0]] = load_build


class _WeightsPickleModule:
    """The ``pickle_module`` :func:`load_weights_file` gives ``torch.load`` on torch < 2.4."""

    Unpickler = _WeightsUnpickler
    UnpicklingError = pickle.UnpicklingError
    __name__ = 't2r_plugin.compat.weights_pickle'

    @staticmethod
    def load(file, **kwargs) -> object:
        return _WeightsUnpickler(file, **kwargs).load()


def load_weights_file(f, map_location='cpu') -> object:
    """``torch.load(f, weights_only=True)`` with the mmengine allowlist, on every tested torch.

    torch >= 2.4: torch's weights-only loader with :func:`allow_mmengine_checkpoint_globals`.
    torch 2.1 cannot add globals to its weights-only loader, and that loader refuses to build
    any object but tensors and dicts (a Runner checkpoint's message hub holds
    ``HistoryBuffer`` objects), so the same allowlist is enforced by a restricted unpickler
    handed to ``torch.load`` as its ``pickle_module``.

    Args:
        f: A path or a file object, as for ``torch.load``.
        map_location: As for ``torch.load``.

    Returns:
        The unpickled object.

    Raises:
        pickle.UnpicklingError: The file names a global outside the allowlist (the message says
            ``Unsupported global: GLOBAL <name>``), on either torch.
    """
    import torch

    if torch_has_safe_globals():
        allow_mmengine_checkpoint_globals()
        return torch.load(f, map_location=map_location, weights_only=True)
    return load_weights_file_restricted(f, map_location=map_location)


def load_weights_file_restricted(f, map_location='cpu') -> object:
    """:func:`load_weights_file` through the plugin's restricted unpickler, on any torch.

    What :func:`load_weights_file` does on torch < 2.4; callable on every torch, so that the
    tests check it on both stacks against torch's own weights-only loader.
    """
    import torch

    if not _WeightsUnpickler.allowed:
        _WeightsUnpickler.allowed = _weights_only_globals()
    return torch.load(
        f, map_location=map_location, weights_only=False, pickle_module=_WeightsPickleModule
    )


def _route_mmengine_local_loader() -> None:
    """Make mmengine's ``load_checkpoint`` of a local file read it with the allowlist."""
    import os.path as osp

    from mmengine.runner.checkpoint import CheckpointLoader

    current = CheckpointLoader._schemes.get('')
    if getattr(current, 't2r_patched', False):
        return

    def load_from_local(filename, map_location):
        filename = osp.expanduser(filename)
        if not osp.isfile(filename):
            raise FileNotFoundError(f'{filename} can not be found.')
        return load_weights_file(filename, map_location=map_location)

    load_from_local.t2r_patched = True  # type: ignore[attr-defined]
    CheckpointLoader.register_scheme(prefixes='', loader=load_from_local, force=True)


def patch_mmengine_cpu_dist_init() -> bool:
    """Make mmengine's ``init_dist('pytorch')`` work on a CPU-only torch (gloo).

    mmengine 0.10.7 calls ``torch.cuda.set_device(local_rank)`` before
    ``init_process_group``; a CPU-only torch has no ``torch._C._cuda_setDevice``, so every
    ``torchrun ... --launcher pytorch`` run dies there. Without an accelerator there is no
    device to select, so the process group is initialised directly (env:// from torchrun).
    """
    import torch
    from mmengine.device import is_mlu_available, is_musa_available, is_npu_available
    from mmengine.dist import utils as dist_utils

    original = dist_utils._init_dist_pytorch
    if getattr(original, 't2r_patched', False):
        return True

    def _init_dist_pytorch(backend, init_backend='torch', **kwargs) -> None:
        accelerator = (
            torch.cuda.is_available()
            or is_mlu_available()
            or is_npu_available()
            or is_musa_available()
        )
        if accelerator or init_backend != 'torch':
            return original(backend, init_backend=init_backend, **kwargs)
        torch.distributed.init_process_group(backend=backend, **kwargs)

    _init_dist_pytorch.t2r_patched = True  # type: ignore[attr-defined]
    dist_utils._init_dist_pytorch = _init_dist_pytorch  # init_dist looks it up at call time
    return True


def patch_mmengine_cpu_ddp() -> bool:
    """Drop ``device_ids`` when mmengine wraps a CPU module in ``MMDistributedDataParallel``.

    mmengine's ``Runner.wrap_model`` passes ``device_ids=[LOCAL_RANK]``, which torch refuses
    for a module on the CPU; GPU modules keep them.
    """
    from mmengine.model.wrappers import MMDistributedDataParallel

    original = MMDistributedDataParallel.__init__
    if getattr(original, 't2r_patched', False):
        return True

    def __init__(self, module, detect_anomalous_params: bool = False, **kwargs) -> None:
        devices = {p.device.type for p in module.parameters()}
        if kwargs.get('device_ids') is not None and devices == {'cpu'}:
            kwargs['device_ids'] = None
        original(self, module, detect_anomalous_params=detect_anomalous_params, **kwargs)

    __init__.t2r_patched = True  # type: ignore[attr-defined]
    MMDistributedDataParallel.__init__ = __init__
    return True


def apply_all() -> None:
    """Check the stack, then apply every compatibility fix (idempotent)."""
    check_stack()
    patch_spconv_cpu_stream()
    allow_mmengine_checkpoint_globals()
    patch_mmengine_cpu_dist_init()
    patch_mmengine_cpu_ddp()
