"""Text-routed sensor fusion: the prompt and the BEV features choose how much of each sensor.

Each sensor's map is projected to ``C`` channels (1 x 1 conv, BN, ReLU). The weight of sensor
``s`` at cell ``(h, w)`` of sample ``b`` is a softmax over the sensors present in the sample,

    w[b, s, h, w] = softmax_s( t[b, s] + c[b, s, h, w] ),   over {s : valid[b, s]},

of a per-sample logit ``t`` from the prompt (an MLP on the max-pooled token features: a
prompt about motion or speed can lean on radar, one about shape on LiDAR) and a per-cell
logit ``c`` from the projected maps (a 3 x 3 conv over their concatenation: where one sensor
has returns and the other has none). The output is ``sum_s w_s * proj_s``.

With ``min_weight = m > 0`` every present sensor keeps at least ``m`` at every cell:
``w = m + (1 - n m) softmax``, ``n`` the number of present sensors (``m < 1 / S``). Without a
floor the softmax can settle on one sensor everywhere, and then the other sensor's weight and
its gradient both vanish: a text-routed model trained on synthetic radar + LiDAR came out with
a mean radar weight of 2e-8 (benchmarks/README.md, "Grounding with radar, LiDAR and both").
A missing sensor
gets weight exactly 0 and its map is zeroed before the projection and after it, so neither its
weight nor the output depend on what its branch produced; a sample with no sensor at all gets
all-zero weights and a zero map.
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Union

import torch
from mmcv.cnn import ConvModule
from mmdet3d.registry import MODELS
from torch import Tensor, nn

from ..text_encoders import TextFeatures
from ..text_fusion.base import check_text_pool, pool_text
from .base import BaseSensorFusion


@MODELS.register_module()
class TextRoutedSensorFusion(BaseSensorFusion):
    """Per-sample (prompt) and per-cell (features) softmax weighting of the sensors.

    Args:
        sensors: Sensor names.
        in_channels: ``C_s`` per sensor (or one int for all).
        out_channels: ``C`` of the projected and fused maps.
        text_channels: ``C_t`` of the prompt token features.
        hidden_channels: Width of the prompt MLP.
        text_pool: Sentence vector of the prompt: ``'max'`` (GGF's eq. 5), ``'avg'`` or
            ``'pooled'``.
        cell_kernel: Kernel of the per-cell logit convolution (odd).
        min_weight: Floor of every present sensor's weight, in ``[0, 1 / S)`` (0: the plain
            softmax).
        norm_cfg: Normalisation of the projections.
        init_cfg: mmengine initialisation config.
    """

    uses_text = True

    def __init__(
        self,
        sensors: Sequence[str],
        in_channels: Union[int, Sequence[int]],
        out_channels: int,
        text_channels: int,
        hidden_channels: int = 64,
        text_pool: str = 'max',
        cell_kernel: int = 3,
        min_weight: float = 0.0,
        norm_cfg: Optional[dict] = None,
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(sensors, in_channels, out_channels, init_cfg=init_cfg)
        check_text_pool(type(self).__name__, text_pool)
        if cell_kernel % 2 != 1:
            raise ValueError(f'TextRoutedSensorFusion: cell_kernel must be odd, got {cell_kernel}')
        if not 0.0 <= float(min_weight) < 1.0 / len(self.sensors):
            raise ValueError(
                f'TextRoutedSensorFusion: min_weight must be in [0, 1/{len(self.sensors)}), '
                f'got {min_weight}'
            )
        self.min_weight = float(min_weight)
        self.text_channels = int(text_channels)
        self.text_pool = text_pool
        norm_cfg = norm_cfg or dict(type='BN', eps=1e-3, momentum=0.01)
        self.projections = nn.ModuleList(
            ConvModule(c, self.out_channels, 1, bias=False, norm_cfg=norm_cfg)
            for c in self.in_channels
        )
        num = len(self.sensors)
        self.text_logits = nn.Sequential(
            nn.Linear(self.text_channels, hidden_channels),
            nn.ReLU(inplace=True),
            nn.Linear(hidden_channels, num),
        )
        self.cell_logits = nn.Conv2d(
            num * self.out_channels, num, cell_kernel, padding=cell_kernel // 2
        )

    def project(self, maps: List[Tensor], valid: Tensor) -> List[Tensor]:
        """Each sensor's map projected to ``(B, C, H, W)``, zero where the sensor is missing."""
        maps = self.zero_missing(maps, valid)
        return self.zero_missing([p(x) for p, x in zip(self.projections, maps)], valid)

    def routing_weights(self, projected: List[Tensor], valid: Tensor, text: TextFeatures) -> Tensor:
        """Sensor weights ``(B, S, H, W)``: a softmax over the present sensors, 0 elsewhere.

        Args:
            projected: The S projected maps ``(B, C, H, W)`` (from `project`).
            valid: ``(B, S)`` bool.
            text: The B prompts' features.

        Returns:
            Weights summing to 1 over the sensors at every cell of a sample with at least one
            sensor, each present sensor's at least ``min_weight``; all 0 in a sample with none.
        """
        if text.channels != self.text_channels:
            raise ValueError(
                f'TextRoutedSensorFusion: text tokens have {text.channels} channels, '
                f'the module expects {self.text_channels}'
            )
        sample = self.text_logits(pool_text(text, self.text_pool))  # (B, S)
        logits = self.cell_logits(torch.cat(projected, dim=1)) + sample[:, :, None, None]
        mask = valid[:, :, None, None]
        logits = logits.masked_fill(~mask, float('-inf'))
        # a sample without any sensor: finite logits, then zeroed weights (no NaN, no gradient)
        logits = torch.where(mask.any(1, keepdim=True), logits, torch.zeros_like(logits))
        present = mask.to(logits.dtype)
        weights = logits.softmax(dim=1) * present
        if self.min_weight > 0:
            count = present.sum(dim=1, keepdim=True)  # (B, 1, 1, 1); 0 leaves zeros
            weights = self.min_weight * present + (1 - self.min_weight * count) * weights
        return weights

    def fuse(self, maps: List[Tensor], valid: Tensor, text: Optional[TextFeatures]) -> Tensor:
        """``sum_s w_s * proj_s``, ``(B, out_channels, H, W)``."""
        projected = self.project(maps, valid)
        weights = self.routing_weights(projected, valid, text)
        return sum(weights[:, s : s + 1] * x for s, x in enumerate(projected))
