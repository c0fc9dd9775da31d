"""Loading weights for inference: safely, strictly, and with one-line errors.

mmengine's ``load_checkpoint(..., logger='silent')`` loads whatever matches and leaves the
rest as initialised: a text-blind checkpoint under the T-RadarNet config answers with random
fusion weights, an empty ``state_dict`` answers with random boxes, both with exit status 0.
Here a checkpoint must fit the model:

- the file is read with ``torch.load(weights_only=True)`` semantics (plus the mmengine globals
  that :mod:`t2r_plugin.compat` allowlists; :func:`t2r_plugin.compat.load_weights_file`, the
  same on torch 2.1 and 2.13); a file that cannot be read (random bytes, truncated,
  a refused pickled global) is one :class:`~t2r_plugin.errors.InvalidInputError` line, never
  torch's advice to set ``weights_only=False``;
- missing keys, unexpected keys and shape mismatches are an error that counts them per
  module (``allow_partial=True``, ``t2r infer --allow-partial``, loads what fits and warns);
- an empty ``state_dict`` is always an error;
- expected-missing: the weights of a *frozen* pretrained text encoder come from its model
  files, not from the checkpoint (:mod:`t2r_plugin.models.frozen_weights` leaves them out of
  the checkpoints it saves and checks, when loading, that the rebuilt weights are the ones
  the checkpoint was trained with), so a checkpoint may carry them or not.
"""

from __future__ import annotations

import os
import re
import warnings
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Tuple

import torch
from torch import nn

from t2r_plugin.compat import load_weights_file
from t2r_plugin.errors import InvalidInputError

#: Prefix that DDP wrappers add to parameter names.
_WRAPPER_PREFIX = re.compile(r'^module\.')


@dataclass
class LoadReport:
    """What :func:`load_weights` did.

    Attributes:
        loaded: Number of model tensors taken from the checkpoint.
        missing: Model keys the checkpoint lacks (not counting the expected-missing ones).
        unexpected: Checkpoint keys the model does not have.
        mismatched: ``key -> (checkpoint shape, model shape)``.
        expected_missing: Keys of frozen pretrained encoders the checkpoint leaves out.
    """

    loaded: int = 0
    missing: List[str] = field(default_factory=list)
    unexpected: List[str] = field(default_factory=list)
    mismatched: Dict[str, Tuple[tuple, tuple]] = field(default_factory=dict)
    expected_missing: List[str] = field(default_factory=list)

    @property
    def fits(self) -> bool:
        """Whether every model tensor was loaded and nothing was left over."""
        return not (self.missing or self.unexpected or self.mismatched)


def checkpoint_problem(err: BaseException) -> str:
    """A one-line reason from torch's error, without its ``weights_only=False`` advice."""
    text = str(err)
    refused = re.search(r'unsupported GLOBAL ([\w.]+)', text) or re.search(
        r'Unsupported global: GLOBAL ([\w.]+)', text
    )
    if refused:
        return (
            f'refused: it asks for the pickled global {refused.group(1)}, which a checkpoint '
            f'loaded safely (weights_only) may not hold; only tensors, containers, numbers '
            f'and the mmengine objects t2r-plugin allowlists are read'
        )
    if any(s in text for s in ('Unsupported operand', 'invalid load key', 'Invalid magic number')):
        return 'not a PyTorch checkpoint (the bytes are not a pickle torch can read)'
    if 'zip archive' in text or 'central directory' in text:
        return 'truncated or corrupted checkpoint (its zip archive is incomplete)'
    if isinstance(err, EOFError):
        return 'empty or truncated checkpoint'
    first = next((line.strip() for line in text.splitlines() if line.strip()), '')
    first = re.sub(r'\s*Re-running `torch.load`.*', '', first)
    return f'cannot read the checkpoint ({type(err).__name__}: {first[:200]})'


def read_state_dict(path: str) -> Dict[str, torch.Tensor]:
    """The ``state_dict`` of a checkpoint file, read safely.

    Args:
        path: A ``.pth`` file written by mmengine's Runner (a dict with ``state_dict``) or by
            ``torch.save(model.state_dict())``.

    Returns:
        Parameter name -> tensor (a DDP ``module.`` prefix removed), an ``OrderedDict`` that
        keeps the state dict's ``_metadata`` (the frozen-weights records of
        :mod:`t2r_plugin.models.frozen_weights` live there).

    Raises:
        InvalidInputError: A missing or unreadable file, a refused payload, no or an empty
            ``state_dict``, or a value that is not a tensor; always naming the file.
    """
    import t2r_plugin.registration  # noqa: F401  (the mmengine checkpoint allowlist)

    if not os.path.isfile(path):
        raise InvalidInputError(f'{path}: checkpoint not found')
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')  # torch's pickle-protocol notes
            ckpt = load_weights_file(path, map_location='cpu')
    except Exception as err:  # torch raises many types for foreign files
        raise InvalidInputError(f'{path}: {checkpoint_problem(err)}') from None
    state = ckpt.get('state_dict', ckpt) if isinstance(ckpt, Mapping) else None
    if not isinstance(state, Mapping):
        raise InvalidInputError(
            f'{path}: holds a {type(ckpt).__name__}, not a checkpoint with a state_dict'
        )
    if not state:
        raise InvalidInputError(f'{path}: the checkpoint holds an empty state_dict (no weights)')
    out: Dict[str, torch.Tensor] = OrderedDict()
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise InvalidInputError(
                f'{path}: state_dict entry {key!r} is a {type(value).__name__}, not a tensor'
            )
        out[_WRAPPER_PREFIX.sub('', str(key))] = value
    metadata = getattr(state, '_metadata', None)
    if metadata is not None:
        out._metadata = OrderedDict(  # type: ignore[attr-defined]
            (_WRAPPER_PREFIX.sub('', k) if k != 'module' else '', v) for k, v in metadata.items()
        )
    return out


def frozen_weights(model: nn.Module) -> Dict[str, torch.Tensor]:
    """Key -> tensor of the frozen pretrained submodules a checkpoint may leave out.

    Those are the submodules :func:`t2r_plugin.models.frozen_weights.omit_frozen_weights`
    leaves out of the model's state dict (and fills in from the rebuilt model when loading),
    and, for encoders without that hook, the ``encoder`` of a module with ``frozen=True``.
    Their weights come from the text model's files, not from the checkpoint.
    """
    out: Dict[str, torch.Tensor] = {}
    for name, module in model.named_modules():
        record = getattr(module, '_frozen_weights', None)
        sub_name = getattr(record, 'name', None)
        if sub_name is None and getattr(module, 'frozen', False) is True:
            sub_name = 'encoder'
        sub = getattr(module, sub_name, None) if sub_name else None
        if not isinstance(sub, nn.Module):
            continue
        prefix = f'{name}.{sub_name}.' if name else f'{sub_name}.'
        for key, value in sub.state_dict().items():
            out[prefix + key] = value
    return out


def _by_module(keys: List[str]) -> str:
    counts = Counter(k.split('.')[0] for k in keys)
    return ', '.join(f'{m}: {n}' for m, n in counts.most_common())


def describe_mismatch(report: LoadReport, num_model_keys: int) -> str:
    """One line: how many keys are missing / unexpected / mismatched, and in which modules."""
    parts = []
    if report.missing:
        parts.append(
            f'{len(report.missing)} of {num_model_keys} model tensors missing from the '
            f'checkpoint ({_by_module(report.missing)}; e.g. {report.missing[0]})'
        )
    if report.unexpected:
        parts.append(
            f'{len(report.unexpected)} checkpoint tensors the model does not have '
            f'({_by_module(report.unexpected)}; e.g. {report.unexpected[0]})'
        )
    if report.mismatched:
        key, (got, want) = next(iter(report.mismatched.items()))
        parts.append(
            f'{len(report.mismatched)} with another shape ({_by_module(list(report.mismatched))};'
            f' e.g. {key}: checkpoint {tuple(got)}, model {tuple(want)})'
        )
    return '; '.join(parts)


def load_weights(
    model: nn.Module,
    path: str,
    allow_partial: bool = False,
    state: Optional[Dict[str, torch.Tensor]] = None,
) -> LoadReport:
    """Load a checkpoint into ``model``, refusing one that does not fit it.

    Args:
        model: The built model.
        path: The checkpoint file.
        allow_partial: Load the tensors that fit and warn about the rest instead of raising
            (for the rare legitimate case, e.g. a backbone-only checkpoint).
        state: The file's :func:`read_state_dict`, if already read (``path`` then only names
            it in messages).

    Returns:
        The :class:`LoadReport`.

    Raises:
        InvalidInputError: Any problem of :func:`read_state_dict`; without ``allow_partial``
            missing, unexpected or mismatched keys (counted per module); with it, a
            checkpoint of which no tensor fits.
    """
    if state is None:
        state = read_state_dict(path)
    optional = frozen_weights(model)
    own = dict(model.state_dict())
    own.update(optional)  # present or absent, both fine
    report = LoadReport()
    report.missing = [k for k in own if k not in state and k not in optional]
    report.expected_missing = [k for k in own if k not in state and k in optional]
    report.unexpected = [k for k in state if k not in own]
    fitting: Dict[str, torch.Tensor] = OrderedDict()
    if hasattr(state, '_metadata'):
        fitting._metadata = state._metadata  # type: ignore[attr-defined]
    for key, value in state.items():
        if key not in own:
            continue
        if tuple(value.shape) != tuple(own[key].shape):
            report.mismatched[key] = (tuple(value.shape), tuple(own[key].shape))
        else:
            fitting[key] = value
    if not report.fits:
        message = f'{path}: does not fit the model: {describe_mismatch(report, len(own))}'
        if not allow_partial:
            raise InvalidInputError(
                f'{message}. Is it a checkpoint of this config? (--allow-partial / '
                f'allow_partial=True loads only what fits)'
            )
        if not fitting:
            raise InvalidInputError(f'{message}; no tensor of it fits the model')
        warnings.warn(f'{message}; loading the {len(fitting)} tensors that fit', stacklevel=2)
    try:
        model.load_state_dict(fitting, strict=False)
    except RuntimeError as err:  # e.g. frozen weights rebuilt from another text model
        first = next((x.strip() for x in str(err).splitlines() if x.strip()), '')
        raise InvalidInputError(f'{path}: {first}') from None
    report.loaded = len(fitting)
    return report
