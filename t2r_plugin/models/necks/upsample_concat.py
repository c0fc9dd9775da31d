"""Bring every stage to the stage-1 resolution and concatenate (SECONDFPN's
deblocks), shared by DeformableFPN, ASPPNeck and CSPFPN."""
from typing import List, Sequence

import numpy as np
import torch
from mmcv.cnn import build_conv_layer, build_norm_layer, build_upsample_layer
from mmengine.model import BaseModule
from torch import Tensor, nn


def check_stage_inputs(neck: str, feats: Sequence[Tensor],
                       in_channels: Sequence[int],
                       upsample_strides: Sequence[float]) -> None:
    """Raise a clear ValueError unless ``feats`` fit the neck's settings.

    Every stage must have its configured channels, and stage ``i`` upsampled
    by ``upsample_strides[i]`` must land on the same H x W as the others.
    """
    if len(feats) != len(in_channels):
        raise ValueError(f'{neck}: expected {len(in_channels)} feature maps, '
                         f'got {len(feats)}')
    target = None
    for i, (feat, channels, stride) in enumerate(
            zip(feats, in_channels, upsample_strides)):
        if feat.dim() != 4 or feat.shape[1] != channels:
            raise ValueError(f'{neck}: stage {i + 1} must be B x {channels} x'
                             f' H x W, got shape {tuple(feat.shape)}')
        size = tuple(_upsampled(s, stride) for s in feat.shape[-2:])
        if target is None:
            target = size
        elif size != target:
            raise ValueError(
                f'{neck}: stage {i + 1} is {feat.shape[-2]}x{feat.shape[-1]} '
                f'and upsample stride {stride} makes it {size[0]}x{size[1]},'
                f' but stage 1 becomes {target[0]}x{target[1]}; the stage '
                f'sizes must be the stage-1 size divided by the strides')


def _upsampled(size: int, stride: float) -> int:
    if stride >= 1:
        return int(size * stride)
    step = int(np.round(1 / stride))
    return (size - step) // step + 1


class UpsampleConcat(BaseModule):
    """Per stage: transposed conv by ``stride`` (a strided conv when the
    stride is below 1) + norm + ReLU, then concatenation over channels.

    Args:
        in_channels (list[int]): Channels of the stages.
        out_channels (list[int]): Channels each stage contributes.
        upsample_strides (list[float]): Upsampling factor of each stage.
        norm_cfg (dict): Norm config.
        upsample_cfg (dict): Transposed-conv config.
        conv_cfg (dict): Conv config for strides below 1.
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 in_channels: Sequence[int],
                 out_channels: Sequence[int],
                 upsample_strides: Sequence[float],
                 norm_cfg: dict,
                 upsample_cfg: dict = dict(type='deconv', bias=False),
                 conv_cfg: dict = dict(type='Conv2d', bias=False),
                 init_cfg=None) -> None:
        super().__init__(init_cfg=init_cfg)
        if not len(in_channels) == len(out_channels) == len(upsample_strides):
            raise ValueError(
                f'in_channels {list(in_channels)}, out_channels '
                f'{list(out_channels)} and upsample_strides '
                f'{list(upsample_strides)} must have the same length')
        blocks = []
        for cin, cout, stride in zip(in_channels, out_channels,
                                     upsample_strides):
            if stride >= 1:
                layer = build_upsample_layer(
                    upsample_cfg,
                    in_channels=cin,
                    out_channels=cout,
                    kernel_size=int(stride),
                    stride=int(stride))
            else:
                step = int(np.round(1 / stride))
                layer = build_conv_layer(
                    conv_cfg, cin, cout, kernel_size=step, stride=step)
            blocks.append(
                nn.Sequential(layer,
                              build_norm_layer(norm_cfg, cout)[1],
                              nn.ReLU(inplace=True)))
        self.deblocks = nn.ModuleList(blocks)

    def forward(self, feats: Sequence[Tensor]) -> Tensor:
        """Args: feats, ``B x Ci x Hi x Wi``. Returns ``B x sum(out) x H x W``.
        """
        ups: List[Tensor] = [blk(f) for blk, f in zip(self.deblocks, feats)]
        return torch.cat(ups, dim=1) if len(ups) > 1 else ups[0]
