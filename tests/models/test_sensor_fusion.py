"""Sensor-fusion modules: shapes, gradients, exact exclusion of missing sensors, weights."""

import pytest
import torch
from mmdet3d.registry import MODELS

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.models.sensor_fusion import (
    BaseSensorFusion,
    ConcatConvSensorFusion,
    TextRoutedSensorFusion,
)
from t2r_plugin.testing import random_text_features

SENSORS = ['radar', 'lidar']
CHANNELS = {'radar': 6, 'lidar': 10}
B, H, W, C, CT = 3, 8, 10, 12, 16


def maps(seed=0, requires_grad=False):
    gen = torch.Generator().manual_seed(seed)
    return {
        s: torch.randn(B, CHANNELS[s], H, W, generator=gen).requires_grad_(requires_grad)
        for s in SENSORS
    }


def build(kind):
    common = dict(sensors=SENSORS, in_channels=[CHANNELS[s] for s in SENSORS], out_channels=C)
    if kind == 'concat':
        cfg = dict(type='ConcatConvSensorFusion', **common)
    else:
        cfg = dict(type='TextRoutedSensorFusion', text_channels=CT, hidden_channels=8, **common)
    torch.manual_seed(0)
    return MODELS.build(cfg)


@pytest.mark.parametrize('kind', ['concat', 'routed'])
def test_shapes_and_gradients_reach_every_input_and_the_text(kind):
    module = build(kind)
    assert isinstance(module, BaseSensorFusion)
    assert module.uses_text == (kind == 'routed')
    feats = maps(requires_grad=True)
    text = random_text_features(B, CT, seed=1)
    text.tokens.requires_grad_(True)
    out = module(feats, text=text)
    assert out.shape == (B, C, H, W)
    # a list in sensor order is the same input as the dict (in any order)
    reordered = {s: feats[s] for s in reversed(SENSORS)}
    assert torch.equal(module([feats[s] for s in SENSORS], text=text), out)
    assert torch.equal(module(reordered, text=text), out)
    (out * torch.randn_like(out)).sum().backward()
    for s in SENSORS:
        assert feats[s].grad is not None and feats[s].grad.abs().sum() > 0, s
    if kind == 'routed':
        assert text.tokens.grad is not None and text.tokens.grad.abs().sum() > 0
    for name, p in module.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize('kind', ['concat', 'routed'])
@pytest.mark.parametrize('train', [False, True])
def test_a_missing_sensor_is_excluded_exactly(kind, train):
    module = build(kind).train(train)
    text = random_text_features(B, CT, seed=1)
    valid = torch.tensor([[True, True], [True, False], [False, True]])
    feats = maps(0)
    garbage = {s: x.clone() for s, x in feats.items()}
    garbage['lidar'][1] = torch.randn(CHANNELS['lidar'], H, W) * 100
    garbage['radar'][2] = float('nan')  # not even NaN leaks out of a missing sensor
    a = module(feats, valid, text)
    b = module(garbage, valid, text)
    assert torch.isfinite(b).all()
    assert torch.equal(a, b)
    # and the missing sensor matters when it is present
    c = module(garbage, torch.ones_like(valid), text) if kind == 'concat' else None
    if c is not None:
        assert not torch.allclose(a[1], c[1])


def test_routing_weights_sum_to_one_over_present_sensors_and_follow_the_prompt():
    module = build('routed').eval()
    text = random_text_features(B, CT, seed=1)
    valid = torch.tensor([[True, True], [True, False], [False, False]])
    projected = module.project(list(maps(0).values()), valid)
    w = module.routing_weights(projected, valid, text)
    assert w.shape == (B, len(SENSORS), H, W)
    assert torch.allclose(w[0].sum(0), torch.ones(H, W))
    assert (w[0] > 0).all() and (w[0] < 1).all()
    assert torch.equal(w[1, 0], torch.ones(H, W)) and torch.equal(w[1, 1], torch.zeros(H, W))
    assert torch.equal(w[2], torch.zeros(2, H, W))  # no sensor: no weight, and no NaN
    out = module(maps(0), valid, text)
    assert torch.equal(out[2], torch.zeros(C, H, W))
    # the same maps under another prompt are weighted differently (per sample) ...
    other = random_text_features(B, CT, seed=7)
    w_other = module.routing_weights(projected, valid, other)
    assert not torch.allclose(w[0], w_other[0])
    # ... and the weights vary over the cells (per cell)
    assert w[0, 0].std() > 0


def test_clear_errors():
    module = build('routed')
    text = random_text_features(B, CT)
    feats = maps()
    with pytest.raises(ValueError, match=r"sensors \['radar', 'lidar'\], got \['radar'\]"):
        module({'radar': feats['radar']}, text=text)
    with pytest.raises(ValueError, match="sensor 'lidar' needs a BEV map \\(B, 10, H, W\\)"):
        module({'radar': feats['radar'], 'lidar': feats['radar']}, text=text)
    with pytest.raises(ValueError, match='one BEV grid'):
        module({'radar': feats['radar'], 'lidar': feats['lidar'][..., :5]}, text=text)
    with pytest.raises(ValueError, match=r'valid must be a \(3, 2\) bool mask'):
        module(feats, torch.ones(3, 2), text)
    with pytest.raises(ValueError, match='needs the prompt features'):
        module(feats)
    with pytest.raises(ValueError, match='2 prompts for 3 BEV maps'):
        module(feats, text=random_text_features(2, CT))
    with pytest.raises(ValueError, match='sensors must be distinct'):
        ConcatConvSensorFusion(['radar', 'radar'], 4, 4)
    with pytest.raises(ValueError, match='1 in_channels for 2 sensors'):
        TextRoutedSensorFusion(SENSORS, [4], 4, text_channels=CT)


def test_a_weight_floor_keeps_every_present_sensor_and_still_sums_to_one():
    torch.manual_seed(0)
    common = dict(sensors=SENSORS, in_channels=[CHANNELS[s] for s in SENSORS], out_channels=C)
    plain = TextRoutedSensorFusion(text_channels=CT, hidden_channels=8, **common).eval()
    floored = TextRoutedSensorFusion(
        text_channels=CT, hidden_channels=8, min_weight=0.2, **common
    ).eval()
    floored.load_state_dict(plain.state_dict())
    # logits that put the radar at ~0 without a floor (a collapsed routing)
    with torch.no_grad():
        plain.text_logits[-1].bias.copy_(torch.tensor([-40.0, 40.0]))
        floored.text_logits[-1].bias.copy_(torch.tensor([-40.0, 40.0]))
    text = random_text_features(B, CT, seed=1)
    valid = torch.tensor([[True, True], [True, False], [False, False]])
    projected = plain.project(list(maps(0).values()), valid)
    w_plain = plain.routing_weights(projected, valid, text)
    w = floored.routing_weights(projected, valid, text)
    assert w_plain[0, 0].max() < 1e-6
    assert torch.allclose(w[0, 0], torch.full((H, W), 0.2))  # floored, not gone
    assert torch.allclose(w[0].sum(0), torch.ones(H, W))
    # w = m + (1 - n m) softmax, exactly
    assert torch.allclose(w[0], 0.2 + 0.6 * w_plain[0])
    # a lone sensor still gets all of it, and no sensor gets nothing
    assert torch.equal(w[1, 0], torch.ones(H, W)) and torch.equal(w[1, 1], torch.zeros(H, W))
    assert torch.equal(w[2], torch.zeros(2, H, W))
    # the radar's features still reach the output (and its projection a gradient)
    both = torch.ones(B, 2, dtype=torch.bool)
    radar_changed = dict(maps(0), radar=maps(5)['radar'])
    assert not torch.allclose(floored(maps(0), both, text), floored(radar_changed, both, text))
    assert torch.allclose(plain(maps(0), both, text), plain(radar_changed, both, text), atol=1e-5)
    with pytest.raises(ValueError, match=r'min_weight must be in \[0, 1/2\)'):
        TextRoutedSensorFusion(text_channels=CT, min_weight=0.5, **common)
