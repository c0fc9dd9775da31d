"""``BaseSensorFusion``: the interface of radar + LiDAR BEV fusion and its input checks, on a
concatenate-and-convolve module written here on the base (what a new module does)."""

import pytest
import torch
from torch import nn

from t2r_plugin.models import BaseSensorFusion


class ConcatConvFusion(BaseSensorFusion):
    """Concatenate the sensors' maps and mix them with a 1x1 convolution."""

    def __init__(self, in_channels, out_channels, init_cfg=None):
        super().__init__(in_channels, out_channels, init_cfg=init_cfg)
        self.mix = nn.Conv2d(sum(self.in_channels), self.out_channels, 1)

    def fuse(self, maps):
        return self.mix(torch.cat(maps, dim=1))


class WrongShape(ConcatConvFusion):
    def fuse(self, maps):
        return super().fuse(maps)[:, :, :-1]


def test_fuses_one_map_per_sensor_into_one():
    fusion = ConcatConvFusion([64, 32], 48)
    radar, lidar = torch.randn(2, 64, 10, 12, requires_grad=True), torch.randn(2, 32, 10, 12)
    lidar.requires_grad_(True)
    out = fusion([radar, lidar])
    assert out.shape == (2, 48, 10, 12)
    want = fusion.mix(torch.cat([radar, lidar], dim=1))
    torch.testing.assert_close(out, want)
    out.sum().backward()
    assert radar.grad.abs().sum() > 0 and lidar.grad.abs().sum() > 0
    assert all(p.grad is not None for p in fusion.parameters())


@pytest.mark.parametrize(
    'maps, message',
    [
        ([torch.zeros(1, 4, 6, 6)], 'expected 2 BEV maps, got 1'),
        ([torch.zeros(1, 4, 6, 6), torch.zeros(1, 3, 6, 6)], r'BEV map 1 must be \(B, 2, H, W\)'),
        ([torch.zeros(1, 4, 6, 6), torch.zeros(1, 2, 6, 5)], 'must share batch size and grid'),
        ([torch.zeros(1, 4, 6, 6), torch.zeros(2, 2, 6, 6)], 'must share batch size and grid'),
        ([torch.zeros(4, 6, 6), torch.zeros(1, 2, 6, 6)], r'BEV map 0 must be \(B, 4, H, W\)'),
    ],
)
def test_maps_that_do_not_fit_are_named(maps, message):
    with pytest.raises(ValueError, match=message):
        ConcatConvFusion([4, 2], 8)(maps)


def test_bad_sizes_and_outputs_are_refused():
    with pytest.raises(ValueError, match='two or more sensors'):
        ConcatConvFusion([4], 8)
    with pytest.raises(ValueError, match='out_channels must be >= 1'):
        ConcatConvFusion([4, 2], 0)
    with pytest.raises(ValueError, match=r'WrongShape.fuse returned \(1, 8, 5, 6\)'):
        WrongShape([4, 2], 8)([torch.zeros(1, 4, 6, 6), torch.zeros(1, 2, 6, 6)])
    with pytest.raises(NotImplementedError, match='must implement fuse'):
        BaseSensorFusion([4, 2], 8)([torch.zeros(1, 4, 6, 6), torch.zeros(1, 2, 6, 6)])
