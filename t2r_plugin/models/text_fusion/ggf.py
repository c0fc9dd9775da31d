"""Gated Graph Fusion (GGF, eqs. (1)-(6) of the paper) and the multi-stage wrapper.

One stage, for BEV features ``F_R`` (B, C, H, W) and prompt tokens ``F_T`` (B, L, C_t):

* Max-Relative graph conv: ``F~ = max_j (F_i - F_j) W_agg``           (eq. 3)
* update with a residual concat: ``F^ = (F~ W_update) (+) F_i``         (eq. 4, 2C wide)
  and a 1x1 projection back to C, so that ``F_G(R)`` is (B, C, H, W) as the paper states
* ``F^_T = MaxPool_tokens(F_T)`` over valid tokens                    (eq. 5)
* ``F_R|T = F_G ⊙ σ(F^_T W_T) + F_G``                                   (eq. 6)

Ablations of the paper's Table (GGF rows): ``graph='conv'`` replaces the graph aggregation by a
plain 3x3 convolution (GConv → Conv); ``text_pool='avg'`` pools tokens by their mean
(MaxPool → AvgPool).
"""

from __future__ import annotations

from typing import List, Optional, Sequence

import torch
from mmcv.cnn import ConvModule
from mmdet3d.registry import MODELS
from mmengine.model import BaseModule
from torch import Tensor, nn

from ..text_encoders import TextFeatures
from .base import BaseFusion
from .graph import max_relative_aggregate

__all__ = ['GatedGraphFusion', 'MultiStageFusion']


@MODELS.register_module()
class GatedGraphFusion(BaseFusion):
    """One GGF stage: graph-aggregated BEV features gated by the pooled prompt.

    Args:
        in_channels (int): BEV channels C.
        text_channels (int): Text feature width C_t.
        k (int): Neighbour shift step of the Max-Relative aggregation, in BEV cells (the
            reference's K = 2).
        graph (str): ``'max_relative'`` (the paper) or ``'conv'`` (ablation GConv → Conv).
        text_pool (str): ``'max'`` (the paper), ``'avg'`` (ablation) or ``'pooled'``.
        norm_cfg (dict): Norm after each projection.
        act_cfg (dict): Activation after each projection.
        init_cfg (dict, optional): mmengine init config.

    Raises:
        ValueError: An unknown ``graph`` or ``text_pool``.
    """

    GRAPHS = ('max_relative', 'conv')

    def __init__(
        self,
        in_channels: int,
        text_channels: int,
        k: int = 2,
        graph: str = 'max_relative',
        text_pool: str = 'max',
        norm_cfg: dict = dict(type='BN2d', eps=1e-3, momentum=0.01),
        act_cfg: dict = dict(type='ReLU'),
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(in_channels, text_channels, text_pool, init_cfg)
        if graph not in self.GRAPHS:
            raise ValueError(f'GatedGraphFusion: graph must be one of {self.GRAPHS}, got {graph!r}')
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f'GatedGraphFusion: k must be an integer >= 1, got {k!r}')
        self.k = k
        self.graph = graph
        conv = dict(conv_cfg=dict(type='Conv2d'), norm_cfg=norm_cfg, act_cfg=act_cfg)
        if graph == 'max_relative':
            self.w_agg = ConvModule(in_channels, in_channels, 1, **conv)
        else:
            self.w_agg = ConvModule(in_channels, in_channels, 3, padding=1, **conv)
        self.w_update = ConvModule(in_channels, in_channels, 1, **conv)
        self.w_out = ConvModule(2 * in_channels, in_channels, 1, **conv)
        self.w_text = nn.Linear(text_channels, in_channels)

    def graph_features(self, x: Tensor) -> Tensor:
        """``F_G(R)`` of eqs. (3)-(4): graph aggregation, update, residual concat, projection.

        Args:
            x (Tensor): BEV features ``(B, C, H, W)``.

        Returns:
            Tensor: ``(B, C, H, W)``.
        """
        if self.graph == 'max_relative' and self.k >= max(x.shape[-2:]):
            # no cell has a neighbour: the graph branch would be zeros, silently
            raise ValueError(
                f'GatedGraphFusion: k={self.k} is not smaller than the {x.shape[-2]} x '
                f'{x.shape[-1]} BEV map, so no cell has a graph neighbour; use a smaller k'
            )
        agg = max_relative_aggregate(x, self.k) if self.graph == 'max_relative' else x
        updated = self.w_update(self.w_agg(agg))
        return self.w_out(torch.cat([updated, x], dim=1))

    def fuse(self, x: Tensor, text: TextFeatures) -> Tensor:
        """Eq. (6), ``F_G ⊙ σ(F^_T W_T) + F_G``: x ``(B, C, H, W)`` -> ``(B, C, H, W)``."""
        g = self.graph_features(x)
        gate = self.w_text(self.sentence_vector(text)).sigmoid()
        return g * gate[:, :, None, None] + g


@MODELS.register_module()
class MultiStageFusion(BaseModule):
    """Applies one fusion module per backbone stage (GGF-FPN when ``stage`` is GGF).

    Args:
        stage (dict): Config of the per-stage fusion (``in_channels``/``text_channels`` are
            filled in).
        in_channels (Sequence[int]): Channels of every backbone output, e.g.
            ``[64, 128, 256]``.
        text_channels (int): Text feature width C_t.
        stages (Sequence[int], optional): Indices of the stages to fuse (others pass
            through); None: all.
        init_cfg (dict, optional): mmengine init config.

    Raises:
        ValueError: A stage index out of range.
    """

    def __init__(
        self,
        stage: dict,
        in_channels: Sequence[int],
        text_channels: int,
        stages: Optional[Sequence[int]] = None,
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(init_cfg=init_cfg)
        self.in_channels = list(in_channels)
        self.stages = list(range(len(self.in_channels))) if stages is None else list(stages)
        bad = [s for s in self.stages if not 0 <= s < len(self.in_channels)]
        if bad:
            raise ValueError(
                f'MultiStageFusion: stages {bad} out of range for '
                f'{len(self.in_channels)} backbone outputs'
            )
        self.fusions = nn.ModuleList(
            MODELS.build(dict(stage, in_channels=self.in_channels[s], text_channels=text_channels))
            for s in self.stages
        )

    def forward(self, feats: Sequence[Tensor], text: TextFeatures) -> List[Tensor]:
        """Fuse every selected stage.

        Args:
            feats (Sequence[Tensor]): Backbone outputs, stage i of shape
                ``(B, in_channels[i], H_i, W_i)``.
            text (TextFeatures): Prompt features with B rows.

        Returns:
            list[Tensor]: The same shapes.

        Raises:
            ValueError: Not as many outputs as ``in_channels``.
        """
        feats = list(feats)
        if len(feats) != len(self.in_channels):
            raise ValueError(
                f'MultiStageFusion: built for {len(self.in_channels)} backbone '
                f'outputs, got {len(feats)}'
            )
        for s, fusion in zip(self.stages, self.fusions):
            feats[s] = fusion(feats[s], text)
        return feats
