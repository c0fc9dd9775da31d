"""Small fixes for the pinned OpenMMLab stack, applied when the plugin registers.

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
  other pickled global is still refused by torch.
* :func:`patch_mmengine_cpu_dist_init` and :func:`patch_mmengine_cpu_ddp`: mmengine's pytorch
  launcher and its DDP wrapper assume CUDA; on a CPU-only torch (gloo) they are made to skip
  the device selection (found by ``tests/training``).
"""

from __future__ import annotations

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


def allow_mmengine_checkpoint_globals() -> None:
    """Allowlist :func:`mmengine_checkpoint_globals` for ``torch.load(weights_only=True)``."""
    import torch

    torch.serialization.add_safe_globals(mmengine_checkpoint_globals())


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
