"""Fixed encodings of the metric position of BEV cells, for modules that act on *where*.

The convolutional backbones, necks and CenterPoint heads of mmdet3d are translation-equivariant:
a module that must treat "on the left" or "25 to 40 m away" differently over the map reads these
channels (:class:`~t2r_plugin.models.text_fusion.PlaceGatedFusion`,
:class:`~t2r_plugin.models.text_fusion.PromptHeatmapPrior`).
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import torch
from torch import Tensor

__all__ = ['BEVPositionEncoder', 'bev_position_encoding', 'num_position_channels']


def bev_position_encoding(
    height: int,
    width: int,
    point_cloud_range: Sequence[float],
    x_step: float = 2.5,
    y_step: float = 1.5,
    device: Optional[torch.device] = None,
) -> Tensor:
    """Fixed encodings of the metric position of every BEV cell centre.

    The BEV map of a pillar detector has rows along y and columns along x (mmdet3d's
    ``PointPillarsScatter``), each stage covering the whole ``point_cloud_range``.

    Args:
        height (int): Rows ``H`` (along y).
        width (int): Columns ``W`` (along x).
        point_cloud_range (Sequence[float]): ``[x0, y0, z0, x1, y1, z1]`` (m).
        x_step (float): Spacing of the soft steps along x (m).
        y_step (float): Spacing of the soft steps along y (m).
        device (torch.device, optional): Where to build it.

    Returns:
        Tensor: ``(K, H, W)``: x, y, range and azimuth scaled to about [-1, 1], then
        ``σ((x - c) / (x_step / 2))`` for steps ``c`` every ``x_step`` m inside the x range and
        the same along y (``K`` is :func:`num_position_channels`).
    """
    x0, y0, _, x1, y1, _ = point_cloud_range
    xs = x0 + (torch.arange(width, device=device, dtype=torch.float32) + 0.5) * (x1 - x0) / width
    ys = y0 + (torch.arange(height, device=device, dtype=torch.float32) + 0.5) * (y1 - y0) / height
    y, x = torch.meshgrid(ys, xs, indexing='ij')  # (H, W) each
    extent = max(abs(x0), abs(x1), abs(y0), abs(y1))
    rng = torch.hypot(x, y)
    channels = [x / extent, y / extent, rng / extent, torch.atan2(y, x) / math.pi]
    for value, lo, hi, step in ((x, x0, x1, x_step), (y, y0, y1, y_step)):
        centres = torch.arange(
            math.ceil(lo / step) * step, hi, step, device=device, dtype=torch.float32
        )
        channels.extend(torch.sigmoid((value[None] - centres[:, None, None]) / (step / 2)))
    return torch.stack(channels)


def num_position_channels(
    point_cloud_range: Sequence[float], x_step: float = 2.5, y_step: float = 1.5
) -> int:
    """``K`` of :func:`bev_position_encoding` (it does not depend on the grid size)."""
    return bev_position_encoding(1, 1, point_cloud_range, x_step, y_step).shape[0]


class BEVPositionEncoder:
    """:func:`bev_position_encoding` of one range and step size, cached per grid and device.

    A plain object (no parameters or buffers: checkpoints do not change with it).

    Args:
        point_cloud_range (Sequence[float]): ``[x0, y0, z0, x1, y1, z1]`` (m).
        x_step (float): Spacing of the soft steps along x (m).
        y_step (float): The same along y (m).
        owner (str): The module using it, for the messages.

    Raises:
        ValueError: A range that is not 6 numbers with x1 > x0 and y1 > y0, or a step <= 0.
    """

    def __init__(
        self,
        point_cloud_range: Sequence[float],
        x_step: float = 2.5,
        y_step: float = 1.5,
        owner: str = 'BEVPositionEncoder',
    ) -> None:
        pcr = [float(v) for v in point_cloud_range]
        if len(pcr) != 6 or pcr[3] <= pcr[0] or pcr[4] <= pcr[1]:
            raise ValueError(
                f'{owner}: point_cloud_range must be [x0, y0, z0, x1, y1, z1] with '
                f'x1 > x0 and y1 > y0, got {list(point_cloud_range)}'
            )
        if min(x_step, y_step) <= 0:
            raise ValueError(f'{owner}: x_step and y_step must be positive, got {(x_step, y_step)}')
        self.point_cloud_range = pcr
        self.x_step = x_step
        self.y_step = y_step
        self.num_channels = num_position_channels(pcr, x_step, y_step)
        self._cache: dict = {}

    def __call__(self, height: int, width: int, device: Optional[torch.device] = None) -> Tensor:
        """The encoding ``(K, H, W)`` of an ``H x W`` map on ``device``."""
        key = (height, width, str(device))
        enc = self._cache.get(key)
        if enc is None:
            enc = bev_position_encoding(
                height, width, self.point_cloud_range, self.x_step, self.y_step, device
            )
            self._cache[key] = enc
        return enc
