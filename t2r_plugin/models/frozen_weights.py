"""Frozen pretrained weights left out of checkpoints, and put back when one is loaded.

A frozen pretrained text encoder is rebuilt from its name or path whenever the model is built
(22.7 M of T-RadarNet's 28.9 M parameters with MiniLM), so a checkpoint need not carry it.
:func:`omit_frozen_weights` makes a module's ``state_dict`` leave out the weights of one of
its submodules and record instead, in the state dict's metadata, where they come from and a
SHA-1 of their bytes; loading such a checkpoint fills the keys in with the rebuilt weights
(plain ``load_state_dict(strict=True)``, mmengine's ``load_checkpoint``, ``init_model``,
``--resume``), after checking that the rebuilt weights are the ones the checkpoint was saved
with. A checkpoint that carries the weights (saved before, or by a model whose weights were
loaded from such a checkpoint and differ from the rebuilt ones) loads as usual, and the
weights are then kept in the checkpoints it saves.

State-dict hooks of ``torch.nn.Module`` do all this, so the parameter names of the model (the
checkpoint format) do not change.
"""

from __future__ import annotations

import hashlib
from typing import Dict, List, Optional

import torch
from torch import nn

from t2r_plugin.errors import FrozenWeightsMismatchError

#: Metadata key (of the module owning the frozen submodule) in a slim state dict.
METADATA_KEY = 'omitted_frozen_weights'


def weights_sha1(module: nn.Module) -> str:
    """SHA-1 of a module's state dict: every key and the bytes of its tensor, in order."""
    digest = hashlib.sha1()
    for key, value in module.state_dict().items():
        digest.update(key.encode())
        flat = value.detach().reshape(-1).contiguous().cpu()
        digest.update(flat.view(torch.uint8).numpy())
    return digest.hexdigest()


class _FrozenState:
    """What a module remembers about its omitted submodule."""

    def __init__(self, name: str, source: str) -> None:
        self.name = name
        self.source = source
        self.sha1: Optional[str] = None  # of the current weights, computed when first needed
        # The current weights were loaded from a checkpoint and differ from the rebuilt ones.
        self.from_checkpoint = False


def omit_frozen_weights(module: nn.Module, name: str, source: str) -> None:
    """Leave the weights of ``module.<name>`` out of ``module``'s state dicts.

    Call it only for a submodule that is frozen (never trained) and rebuilt from ``source``
    whenever ``module`` is built.

    Args:
        module: The owner, e.g. an ``HFTextEncoder``.
        name: Attribute of the frozen submodule, e.g. ``'encoder'``.
        source: Where the weights are rebuilt from (a model name or folder), recorded in the
            checkpoints and named by the error of a mismatch.
    """
    module._frozen_weights = _FrozenState(name, str(source))
    module._register_state_dict_hook(_leave_out)
    module._register_load_state_dict_pre_hook(_fill_in, with_module=True)


def _sha1(module: nn.Module) -> str:
    state = module._frozen_weights
    if state.sha1 is None:
        state.sha1 = weights_sha1(getattr(module, state.name))
    return state.sha1


def _leave_out(module: nn.Module, state_dict: Dict, prefix: str, local_metadata: Dict) -> None:
    """State-dict hook: drop the frozen keys and record their source and SHA-1."""
    state = module._frozen_weights
    if state.from_checkpoint:
        return  # not the rebuilt weights: the checkpoint must carry them
    sub = f'{prefix}{state.name}.'
    for key in [k for k in state_dict if k.startswith(sub)]:
        del state_dict[key]
    local_metadata[METADATA_KEY] = dict(
        submodule=state.name, source=state.source, sha1=_sha1(module)
    )


def _fill_in(
    module: nn.Module,
    state_dict: Dict,
    prefix: str,
    local_metadata: Dict,
    strict: bool,
    missing_keys: List[str],
    unexpected_keys: List[str],
    error_msgs: List[str],
) -> None:
    """Load pre-hook: put the rebuilt weights into a state dict without them, after checking.

    Raises:
        FrozenWeightsMismatchError: The checkpoint recorded another SHA-1 than the rebuilt weights'.
    """
    state = module._frozen_weights
    frozen = getattr(module, state.name)
    sub = f'{prefix}{state.name}.'
    own = frozen.state_dict()
    given = {k[len(sub) :]: v for k, v in state_dict.items() if k.startswith(sub)}
    if given:  # a checkpoint with the weights: loaded as usual
        same = set(given) == set(own) and all(
            given[k].shape == own[k].shape and torch.equal(given[k].to(own[k]), own[k]) for k in own
        )
        state.from_checkpoint = not same
        if not same:
            state.sha1 = None
        return
    # No weights: they are the rebuilt ones, which the module holds already. A slim
    # checkpoint records their SHA-1 (a state dict that lost its metadata does not).
    record = local_metadata.get(METADATA_KEY)
    if record is not None and record.get('sha1') != _sha1(module):
        raise FrozenWeightsMismatchError(
            f'{prefix[:-1] or type(module).__name__}: the checkpoint was saved without the '
            f'frozen weights of {record.get("submodule")!r} (from {record.get("source")}, SHA-1 '
            f'{record.get("sha1")}), and the weights rebuilt here from {state.source} differ '
            f'(SHA-1 {_sha1(module)}): build the model with the text model the checkpoint was '
            f'trained with'
        )
    for key, value in own.items():
        state_dict[sub + key] = value
    state.from_checkpoint = False
