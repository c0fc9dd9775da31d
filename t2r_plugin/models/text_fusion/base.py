"""What every text/BEV fusion module shares: the interface, input checks, sentence vector.

A fusion module takes BEV features ``x`` of shape ``(B, C, H, W)`` and the prompt features
(:class:`~t2r_plugin.models.text_encoders.TextFeatures`, one prompt per BEV map) and returns
``(B, C, H, W)``; it is built with ``in_channels`` (``C``) and ``text_channels`` (``C_t``), so
``MultiStageFusion`` and the text-conditioned detectors take any of them. :class:`BaseFusion`
gives that interface: a new fusion module subclasses it, registers in mmdet3d's ``MODELS`` and
implements ``fuse``.
"""

from __future__ import annotations

from typing import Optional

from mmengine.model import BaseModule
from torch import Tensor

from ..text_encoders import TextFeatures, masked_max_pool, masked_mean_pool

#: Sentence vectors :func:`pool_text` makes: max or mean over the valid tokens, or the text
#: encoder's own pooled vector.
TEXT_POOLS = ('max', 'avg', 'pooled')

__all__ = ['TEXT_POOLS', 'BaseFusion', 'check_fusion_inputs', 'check_text_pool', 'pool_text']


def check_text_pool(name: str, mode: str) -> None:
    """Raise a ValueError naming the module unless ``mode`` is one of :data:`TEXT_POOLS`.

    Args:
        name (str): The fusion module, for the message.
        mode (str): The configured ``text_pool``.
    """
    if mode not in TEXT_POOLS:
        raise ValueError(f'{name}: text_pool must be one of {TEXT_POOLS}, got {mode!r}')


def pool_text(text: TextFeatures, mode: str) -> Tensor:
    """Sentence vector of the prompts.

    Args:
        text (TextFeatures): Tokens ``(B, L, C_t)``, mask ``(B, L)``, pooled ``(B, C_t)``.
        mode (str): ``'max'`` / ``'avg'`` over the valid tokens (eq. (5) of the paper is
            ``'max'``) or ``'pooled'``, the encoder's own vector.

    Returns:
        Tensor: ``(B, C_t)``.

    Raises:
        ValueError: ``mode`` is not one of :data:`TEXT_POOLS`.
    """
    if mode == 'max':
        return masked_max_pool(text.tokens, text.mask)
    if mode == 'avg':
        return masked_mean_pool(text.tokens, text.mask)
    if mode == 'pooled':
        return text.pooled
    raise ValueError(f'text_pool must be one of {TEXT_POOLS}, got {mode!r}')


def check_fusion_inputs(
    name: str, x: Tensor, text: TextFeatures, in_channels: int, text_channels: int
) -> None:
    """Raise a clear ValueError unless the BEV and text inputs fit the fusion module.

    Args:
        name (str): The fusion module, for the messages.
        x (Tensor): BEV features, must be ``(B, in_channels, H, W)``.
        text (TextFeatures): Prompt features, tokens must be ``(B, L, text_channels)``.
        in_channels (int): The module's ``C``.
        text_channels (int): The module's ``C_t``.

    Raises:
        ValueError: Wrong shapes, or not one prompt per BEV map.
    """
    if x.dim() != 4 or x.shape[1] != in_channels:
        raise ValueError(
            f'{name}: expected BEV features (B, {in_channels}, H, W), got {tuple(x.shape)}'
        )
    if text.tokens.dim() != 3 or text.channels != text_channels:
        raise ValueError(
            f'{name}: expected text tokens (B, L, {text_channels}), got {tuple(text.tokens.shape)}'
        )
    if len(text) != x.shape[0]:
        raise ValueError(f'{name}: {x.shape[0]} BEV maps but {len(text)} prompts')


class BaseFusion(BaseModule):
    """Base of a per-stage fusion module: ``forward(x, text)`` checks the inputs, then ``fuse``.

    Args:
        in_channels (int): BEV channels C.
        text_channels (int): Text feature width C_t.
        text_pool (str, optional): Sentence vector the module reads through
            :meth:`sentence_vector` (one of :data:`TEXT_POOLS`); None: the module reads none.
        init_cfg (dict, optional): mmengine init config.

    Raises:
        ValueError: ``text_pool`` is not one of :data:`TEXT_POOLS`.
    """

    def __init__(
        self,
        in_channels: int,
        text_channels: int,
        text_pool: Optional[str] = None,
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(init_cfg=init_cfg)
        if text_pool is not None:
            check_text_pool(type(self).__name__, text_pool)
        self.in_channels = in_channels
        self.text_channels = text_channels
        self.text_pool = text_pool

    def sentence_vector(self, text: TextFeatures) -> Tensor:
        """The prompts' sentence vectors of ``text_pool``.

        Args:
            text (TextFeatures): Prompt features with B rows.

        Returns:
            Tensor: ``(B, C_t)``.
        """
        return pool_text(text, self.text_pool)

    def fuse(self, x: Tensor, text: TextFeatures) -> Tensor:
        """The fusion itself, on checked inputs (see :meth:`forward`)."""
        raise NotImplementedError(f'{type(self).__name__} must implement fuse(x, text)')

    def forward(self, x: Tensor, text: TextFeatures) -> Tensor:
        """Fuse the prompts into the BEV features.

        Args:
            x (Tensor): BEV features ``(B, C, H, W)``.
            text (TextFeatures): Prompt features with B rows, tokens ``(B, L, C_t)``.

        Returns:
            Tensor: Text-conditioned BEV features ``(B, C, H, W)``.

        Raises:
            ValueError: The inputs do not fit ``in_channels`` / ``text_channels``, or not one
                prompt per BEV map.
        """
        check_fusion_inputs(type(self).__name__, x, text, self.in_channels, self.text_channels)
        return self.fuse(x, text)
