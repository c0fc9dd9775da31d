"""MHCA, the cross-attention fusion the paper compares GGF with."""

from __future__ import annotations

from typing import Optional

from mmdet3d.registry import MODELS
from torch import Tensor, nn

from ..text_encoders import TextFeatures
from .base import BaseFusion

__all__ = ['CrossAttentionFusion']


@MODELS.register_module()
class CrossAttentionFusion(BaseFusion):
    """MHCA: every BEV cell attends to the prompt tokens (padding masked out).

    ``out = LayerNorm(F_R + MHA(q=F_R, k=v=F_T))`` per cell, with ``F_T`` projected to C.

    Args:
        in_channels (int): BEV channels C (divisible by ``num_heads``).
        text_channels (int): Text feature width C_t.
        num_heads (int): Attention heads. Defaults to 8.
        dropout (float): Attention dropout probability. Defaults to 0.
        init_cfg (dict, optional): mmengine init config.

    Raises:
        ValueError: ``in_channels`` is not divisible by ``num_heads``.
    """

    def __init__(
        self,
        in_channels: int,
        text_channels: int,
        num_heads: int = 8,
        dropout: float = 0.0,
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(in_channels, text_channels, init_cfg=init_cfg)
        if in_channels % num_heads:
            raise ValueError(
                f'CrossAttentionFusion: in_channels {in_channels} is not '
                f'divisible by num_heads {num_heads}'
            )
        self.attn = nn.MultiheadAttention(
            in_channels,
            num_heads,
            dropout=dropout,
            kdim=text_channels,
            vdim=text_channels,
            batch_first=True,
        )
        self.norm = nn.LayerNorm(in_channels)

    def fuse(self, x: Tensor, text: TextFeatures) -> Tensor:
        """Cross-attention per cell: x ``(B, C, H, W)``, tokens ``(B, L, C_t)`` -> same as x."""
        b, c, h, w = x.shape
        query = x.flatten(2).transpose(1, 2)  # (B, H*W, C)
        attended, _ = self.attn(
            query, text.tokens, text.tokens, key_padding_mask=~text.mask, need_weights=False
        )
        out = self.norm(query + attended)
        return out.transpose(1, 2).reshape(b, c, h, w)
