"""Concatenate the sensors' BEV maps and mix them with a convolution.

The simplest learned sensor fusion, in the manner of mmdet3d BEVFusion's ``ConvFuser``:
channel concatenation followed by a 3 x 3 convolution, batch norm and ReLU. A missing
sensor's channels are zeroed before the convolution, so the output does not depend on them.
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Union

import torch
from mmcv.cnn import ConvModule
from mmdet3d.registry import MODELS
from torch import Tensor

from ..text_encoders import TextFeatures
from .base import BaseSensorFusion


@MODELS.register_module()
class ConcatConvSensorFusion(BaseSensorFusion):
    """``ReLU(BN(conv3x3(concat_s x_s)))``, missing sensors zeroed.

    Args:
        sensors: Sensor names in concatenation order.
        in_channels: ``C_s`` per sensor (or one int for all).
        out_channels: ``C`` of the fused map.
        kernel_size: Convolution kernel (odd; padding keeps the grid).
        norm_cfg: Normalisation layer config.
        init_cfg: mmengine initialisation config.
    """

    def __init__(
        self,
        sensors: Sequence[str],
        in_channels: Union[int, Sequence[int]],
        out_channels: int,
        kernel_size: int = 3,
        norm_cfg: Optional[dict] = None,
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(sensors, in_channels, out_channels, init_cfg=init_cfg)
        if kernel_size % 2 != 1:
            raise ValueError(f'ConcatConvSensorFusion: kernel_size must be odd, got {kernel_size}')
        self.conv = ConvModule(
            sum(self.in_channels),
            self.out_channels,
            kernel_size,
            padding=kernel_size // 2,
            bias=False,
            norm_cfg=norm_cfg or dict(type='BN', eps=1e-3, momentum=0.01),
            act_cfg=dict(type='ReLU'),
        )

    def fuse(self, maps: List[Tensor], valid: Tensor, text: Optional[TextFeatures]) -> Tensor:
        """(B, out_channels, H, W) from the concatenated, missing-zeroed maps."""
        return self.conv(torch.cat(self.zero_missing(maps, valid), dim=1))
