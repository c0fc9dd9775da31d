"""What every sensor-fusion module shares: the interface and its input checks.

``forward(maps)`` takes one BEV map per sensor, in the order of ``in_channels``, each
``(B, C_i, H, W)`` on the same grid, and returns one ``(B, out_channels, H, W)`` map.
"""

from __future__ import annotations

from typing import List, Optional, Sequence

from mmengine.model import BaseModule
from torch import Tensor

__all__ = ['BaseSensorFusion', 'check_sensor_maps']


def check_sensor_maps(name: str, maps: Sequence[Tensor], in_channels: Sequence[int]) -> None:
    """Raise a clear ValueError unless ``maps`` are one BEV map per sensor on one grid.

    Args:
        name (str): The fusion module, for the messages.
        maps (Sequence[Tensor]): One ``(B, C_i, H, W)`` map per sensor.
        in_channels (Sequence[int]): The expected ``C_i`` of each sensor, in order.

    Raises:
        ValueError: Another number of maps, a map that is not 4-D, other channels than
            configured, or maps that differ in batch size or grid (B, H, W).
    """
    if len(maps) != len(in_channels):
        raise ValueError(f'{name}: expected {len(in_channels)} BEV maps, got {len(maps)}')
    first = maps[0]
    for i, (bev, channels) in enumerate(zip(maps, in_channels, strict=True)):
        if bev.dim() != 4 or bev.shape[1] != channels:
            raise ValueError(
                f'{name}: BEV map {i} must be (B, {channels}, H, W), got {tuple(bev.shape)}'
            )
        if bev.shape[0] != first.shape[0] or bev.shape[2:] != first.shape[2:]:
            raise ValueError(
                f'{name}: BEV map {i} is {tuple(bev.shape)}, map 0 {tuple(first.shape)}: the '
                f'sensors must share batch size and grid (B, H, W)'
            )


class BaseSensorFusion(BaseModule):
    """Base of a sensor-fusion module: ``forward(maps)`` checks the inputs, then ``fuse``.

    Args:
        in_channels (Sequence[int]): BEV channels ``C_i`` of each sensor, in input order
            (at least two sensors).
        out_channels (int): Channels ``C`` of the fused map.
        init_cfg (dict, optional): mmengine init config.

    Raises:
        ValueError: Fewer than two sensors, or a channel count below 1.
    """

    def __init__(
        self,
        in_channels: Sequence[int],
        out_channels: int,
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(init_cfg=init_cfg)
        in_channels = [int(c) for c in in_channels]
        if len(in_channels) < 2 or min(in_channels) < 1 or out_channels < 1:
            raise ValueError(
                f'{type(self).__name__}: in_channels must give two or more sensors with >= 1 '
                f'channel and out_channels must be >= 1, got {in_channels} and {out_channels}'
            )
        self.in_channels = in_channels
        self.out_channels = int(out_channels)

    def fuse(self, maps: List[Tensor]) -> Tensor:
        """The fusion itself, on checked inputs (see :meth:`forward`)."""
        raise NotImplementedError(f'{type(self).__name__} must implement fuse(maps)')

    def forward(self, maps: Sequence[Tensor]) -> Tensor:
        """Fuse the sensors' BEV maps into one.

        Args:
            maps (Sequence[Tensor]): One ``(B, C_i, H, W)`` map per sensor, in the order of
                ``in_channels``.

        Returns:
            Tensor: ``(B, out_channels, H, W)``.

        Raises:
            ValueError: The maps do not fit ``in_channels`` or do not share one grid, or
                ``fuse`` returned another shape.
        """
        maps = list(maps)
        check_sensor_maps(type(self).__name__, maps, self.in_channels)
        fused = self.fuse(maps)
        b, _, h, w = maps[0].shape
        if tuple(fused.shape) != (b, self.out_channels, h, w):
            raise ValueError(
                f'{type(self).__name__}.fuse returned {tuple(fused.shape)}, expected '
                f'{(b, self.out_channels, h, w)}'
            )
        return fused
