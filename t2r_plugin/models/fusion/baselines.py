"""The fusions the paper compares GGF with: Hadamard product (HDP) and cross-attention (MHCA).

Both have the per-stage interface of `GatedGraphFusion` (``forward(x, text)``, built with
``in_channels`` and ``text_channels``), so `MultiStageFusion` and the text-conditioned
detectors take any of them.
"""
from __future__ import annotations

from typing import Optional

from mmcv.cnn import ConvModule
from mmdet3d.registry import MODELS
from mmengine.model import BaseModule
from torch import Tensor, nn

from ..text_encoders import TextFeatures
from .ggf import TEXT_POOLS, check_fusion_inputs, pool_text


@MODELS.register_module()
class HadamardFusion(BaseModule):
    """HDP (SeqTR-style): BEV features times the projected sentence vector, then a 1x1 conv.

    ``out = Conv1x1(F_R ⊙ (t W_t))`` with ``t`` the pooled prompt.

    Args:
        in_channels: BEV channels C.
        text_channels: Text feature width C_t.
        text_pool: ``'pooled'`` (the encoder's sentence vector), ``'max'`` or ``'avg'``.
        norm_cfg: Norm of the output conv.
        act_cfg: Activation of the output conv.
        init_cfg: mmengine init config.
    """

    def __init__(self,
                 in_channels: int,
                 text_channels: int,
                 text_pool: str = 'pooled',
                 norm_cfg: dict = dict(type='BN2d', eps=1e-3, momentum=0.01),
                 act_cfg: dict = dict(type='ReLU'),
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg=init_cfg)
        if text_pool not in TEXT_POOLS:
            raise ValueError(f'HadamardFusion: text_pool must be one of {TEXT_POOLS}, '
                             f'got {text_pool!r}')
        self.in_channels = in_channels
        self.text_channels = text_channels
        self.text_pool = text_pool
        self.w_text = nn.Linear(text_channels, in_channels)
        self.out_conv = ConvModule(in_channels, in_channels, 1, norm_cfg=norm_cfg,
                                   act_cfg=act_cfg)

    def forward(self, x: Tensor, text: TextFeatures) -> Tensor:
        """Fuse: x (B, C, H, W), B prompts → (B, C, H, W)."""
        check_fusion_inputs(type(self).__name__, x, text, self.in_channels, self.text_channels)
        t = self.w_text(pool_text(text, self.text_pool))
        return self.out_conv(x * t[:, :, None, None])


@MODELS.register_module()
class CrossAttentionFusion(BaseModule):
    """MHCA: every BEV cell attends to the prompt tokens (padding masked out).

    ``out = LayerNorm(F_R + MHA(q=F_R, k=v=F_T))`` per cell, with ``F_T`` projected to C.

    Args:
        in_channels: BEV channels C (divisible by ``num_heads``).
        text_channels: Text feature width C_t.
        num_heads: Attention heads.
        dropout: Attention dropout.
        init_cfg: mmengine init config.
    """

    def __init__(self,
                 in_channels: int,
                 text_channels: int,
                 num_heads: int = 8,
                 dropout: float = 0.0,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg=init_cfg)
        if in_channels % num_heads:
            raise ValueError(f'CrossAttentionFusion: in_channels {in_channels} is not '
                             f'divisible by num_heads {num_heads}')
        self.in_channels = in_channels
        self.text_channels = text_channels
        self.attn = nn.MultiheadAttention(in_channels, num_heads, dropout=dropout,
                                          kdim=text_channels, vdim=text_channels,
                                          batch_first=True)
        self.norm = nn.LayerNorm(in_channels)

    def forward(self, x: Tensor, text: TextFeatures) -> Tensor:
        """Fuse: x (B, C, H, W), B prompts → (B, C, H, W)."""
        check_fusion_inputs(type(self).__name__, x, text, self.in_channels, self.text_channels)
        b, c, h, w = x.shape
        query = x.flatten(2).transpose(1, 2)  # (B, H*W, C)
        attended, _ = self.attn(query, text.tokens, text.tokens,
                                key_padding_mask=~text.mask, need_weights=False)
        out = self.norm(query + attended)
        return out.transpose(1, 2).reshape(b, c, h, w)
