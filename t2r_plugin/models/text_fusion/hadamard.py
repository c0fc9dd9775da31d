"""HDP, the Hadamard-product fusion the paper compares GGF with (SeqTR-style)."""

from __future__ import annotations

from typing import Optional

from mmcv.cnn import ConvModule
from mmdet3d.registry import MODELS
from torch import Tensor, nn

from ..text_encoders import TextFeatures
from .base import BaseFusion

__all__ = ['HadamardFusion']


@MODELS.register_module()
class HadamardFusion(BaseFusion):
    """HDP: BEV features times the projected sentence vector, then a 1x1 conv.

    ``out = Conv1x1(F_R ⊙ (t W_t))`` with ``t`` the pooled prompt.

    Args:
        in_channels (int): BEV channels C.
        text_channels (int): Text feature width C_t.
        text_pool (str): ``'pooled'`` (the encoder's sentence vector), ``'max'`` or ``'avg'``.
        norm_cfg (dict): Norm of the output conv.
        act_cfg (dict): Activation of the output conv.
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(
        self,
        in_channels: int,
        text_channels: int,
        text_pool: str = 'pooled',
        norm_cfg: dict = dict(type='BN2d', eps=1e-3, momentum=0.01),
        act_cfg: dict = dict(type='ReLU'),
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(in_channels, text_channels, text_pool, init_cfg)
        self.w_text = nn.Linear(text_channels, in_channels)
        self.out_conv = ConvModule(in_channels, in_channels, 1, norm_cfg=norm_cfg, act_cfg=act_cfg)

    def fuse(self, x: Tensor, text: TextFeatures) -> Tensor:
        """``Conv1x1(x ⊙ (t W_t))``: x ``(B, C, H, W)``, B prompts -> ``(B, C, H, W)``."""
        t = self.w_text(self.sentence_vector(text))
        return self.out_conv(x * t[:, :, None, None])
