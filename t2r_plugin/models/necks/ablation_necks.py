"""Necks of the paper's neck ablation, with DeformableFPN's in/out convention.

* :class:`ASPPNeck`: an atrous spatial pyramid pooling module per stage (as
  PillarNeXt's ASPP neck) before the upsample-and-concat.
* :class:`CSPFPN`: YOLOX's CSP path aggregation FPN (mmdet's ``YOLOXPAFPN``,
  top-down and bottom-up CSP fusion across the stages) before the
  upsample-and-concat.

mmdet3d's ``SECONDFPN`` is the third ablation neck.
"""
from typing import List, Sequence

import torch
from mmcv.cnn import ConvModule
from mmengine.model import BaseModule, ModuleList
from torch import Tensor

from mmdet3d.registry import MODELS
from .upsample_concat import UpsampleConcat, check_stage_inputs

_SECOND_INIT = [
    dict(type='Kaiming', layer='ConvTranspose2d'),
    dict(type='Constant', layer='NaiveSyncBatchNorm2d', val=1.0)
]


class ASPPBlock(BaseModule):
    """Residual ASPP: parallel 1x1 / dilated 3x3 convs (+ image pooling),
    concatenated and projected back: ``x + proj(cat(branches(x)))``.

    Args:
        channels (int): ``C``, kept.
        branch_channels (int): Channels of each branch.
        dilations (list[int]): One branch per rate; rate 1 is a 1x1 conv.
        with_image_pool (bool): Add a global-average-pooling branch.
        norm_cfg (dict): Norm config.
    """

    def __init__(self, channels: int, branch_channels: int,
                 dilations: Sequence[int], with_image_pool: bool,
                 norm_cfg: dict) -> None:
        super().__init__()
        conv = dict(norm_cfg=norm_cfg, act_cfg=dict(type='ReLU'), bias=False)
        self.branches = ModuleList([
            ConvModule(channels, branch_channels, 1, **conv) if d == 1 else
            ConvModule(channels, branch_channels, 3, padding=d, dilation=d,
                       **conv) for d in dilations
        ])
        # The pooled branch has one cell per map, so no batch norm there.
        self.image_pool = ConvModule(
            channels, branch_channels, 1, act_cfg=dict(type='ReLU'),
            bias=True) if with_image_pool else None
        n = len(dilations) + int(with_image_pool)
        self.project = ConvModule(n * branch_channels, channels, 1, **conv)

    def forward(self, x: Tensor) -> Tensor:
        """Args: x ``(B, C, H, W)``. Returns ``(B, C, H, W)``."""
        outs = [branch(x) for branch in self.branches]
        if self.image_pool is not None:
            pooled = self.image_pool(x.mean(dim=(2, 3), keepdim=True))
            outs.append(pooled.expand(-1, -1, *x.shape[-2:]))
        return x + self.project(torch.cat(outs, dim=1))


@MODELS.register_module()
class ASPPNeck(BaseModule):
    """ASPP per stage, then transposed-conv upsampling and concatenation.

    Args:
        in_channels (list[int]): Channels of the backbone stages.
        out_channels (list[int]): Channels each stage contributes.
        upsample_strides (list[float]): Upsampling factor of each stage.
        dilations (list[int]): ASPP rates. Defaults to (1, 6, 12, 18).
        branch_channels (int, optional): Per-branch width; defaults to the
            stage's channels // 2.
        with_image_pool (bool): ASPP image-pooling branch. Defaults to True.
        norm_cfg, upsample_cfg, conv_cfg, init_cfg: As ``SECONDFPN``'s.

    Shapes:
        forward(list of ``B x Ci x Hi x Wi``) -> ``[B x sum(out) x H1 x W1]``.
    """

    def __init__(self,
                 in_channels: Sequence[int] = (64, 128, 256),
                 out_channels: Sequence[int] = (128, 128, 128),
                 upsample_strides: Sequence[float] = (1, 2, 4),
                 dilations: Sequence[int] = (1, 6, 12, 18),
                 branch_channels=None,
                 with_image_pool: bool = True,
                 norm_cfg: dict = dict(type='BN', eps=1e-3, momentum=0.01),
                 upsample_cfg: dict = dict(type='deconv', bias=False),
                 conv_cfg: dict = dict(type='Conv2d', bias=False),
                 init_cfg=_SECOND_INIT) -> None:
        super().__init__(init_cfg=init_cfg)
        if not dilations or any(int(d) < 1 for d in dilations):
            raise ValueError(f'ASPPNeck: dilations must be positive ints, '
                             f'got {list(dilations)}')
        self.in_channels = list(in_channels)
        self.out_channels = list(out_channels)
        self.upsample_strides = list(upsample_strides)
        self.blocks = ModuleList([
            ASPPBlock(c, branch_channels or max(1, c // 2),
                      [int(d) for d in dilations], with_image_pool, norm_cfg)
            for c in self.in_channels
        ])
        self.upsample = UpsampleConcat(self.in_channels, self.out_channels,
                                       self.upsample_strides, norm_cfg,
                                       upsample_cfg, conv_cfg)

    def forward(self, x: Sequence[Tensor]) -> List[Tensor]:
        """Args: x, list of ``B x Ci x Hi x Wi``.

        Returns:
            list[Tensor]: One ``B x sum(out_channels) x H1 x W1`` map.
        """
        check_stage_inputs('ASPPNeck', x, self.in_channels,
                           self.upsample_strides)
        return [self.upsample([blk(f) for blk, f in zip(self.blocks, x)])]


@MODELS.register_module()
class CSPFPN(BaseModule):
    """YOLOX CSP-PAFPN across the stages, then upsampling and concatenation.

    The CSP path aggregation is mmdet's ``YOLOXPAFPN`` (each stage half the
    size of the previous one); its per-stage outputs of ``csp_channels``
    are brought to stage-1 resolution by transposed convs and concatenated.

    Args:
        in_channels (list[int]): Channels of the backbone stages.
        out_channels (list[int]): Channels each stage contributes.
        upsample_strides (list[float]): Upsampling factor of each stage.
        csp_channels (int, optional): Width of the PAFPN outputs; defaults to
            ``in_channels[0]``.
        num_csp_blocks (int): Bottlenecks per CSP layer. Defaults to 1.
        use_depthwise (bool): Depthwise separable convs in the PAFPN.
        norm_cfg, upsample_cfg, conv_cfg, init_cfg: As ``SECONDFPN``'s.

    Shapes:
        forward(list of ``B x Ci x Hi x Wi``) -> ``[B x sum(out) x H1 x W1]``.
    """

    def __init__(self,
                 in_channels: Sequence[int] = (64, 128, 256),
                 out_channels: Sequence[int] = (128, 128, 128),
                 upsample_strides: Sequence[float] = (1, 2, 4),
                 csp_channels=None,
                 num_csp_blocks: int = 1,
                 use_depthwise: bool = False,
                 norm_cfg: dict = dict(type='BN', eps=1e-3, momentum=0.01),
                 upsample_cfg: dict = dict(type='deconv', bias=False),
                 conv_cfg: dict = dict(type='Conv2d', bias=False),
                 init_cfg=_SECOND_INIT) -> None:
        super().__init__(init_cfg=init_cfg)
        from mmdet.models.necks import YOLOXPAFPN
        self.in_channels = list(in_channels)
        self.out_channels = list(out_channels)
        self.upsample_strides = list(upsample_strides)
        width = csp_channels or self.in_channels[0]
        self.pafpn = YOLOXPAFPN(
            self.in_channels,
            width,
            num_csp_blocks=num_csp_blocks,
            use_depthwise=use_depthwise,
            norm_cfg=norm_cfg)
        self.upsample = UpsampleConcat([width] * len(self.in_channels),
                                       self.out_channels,
                                       self.upsample_strides, norm_cfg,
                                       upsample_cfg, conv_cfg)

    def forward(self, x: Sequence[Tensor]) -> List[Tensor]:
        """Args: x, list of ``B x Ci x Hi x Wi``, each half the previous.

        Returns:
            list[Tensor]: One ``B x sum(out_channels) x H1 x W1`` map.
        """
        check_stage_inputs('CSPFPN', x, self.in_channels,
                           self.upsample_strides)
        for i in range(1, len(x)):
            if tuple(x[i - 1].shape[-2:]) != tuple(
                    2 * s for s in x[i].shape[-2:]):
                raise ValueError(
                    f'CSPFPN: the PAFPN needs each stage half the size of the'
                    f' previous one; stage {i} is '
                    f'{tuple(x[i - 1].shape[-2:])}, stage {i + 1} is '
                    f'{tuple(x[i].shape[-2:])}')
        return [self.upsample(list(self.pafpn(tuple(x))))]


__all__ = ['ASPPBlock', 'ASPPNeck', 'CSPFPN']

