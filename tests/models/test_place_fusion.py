"""PlaceGatedFusion (PGF): shapes, gradients, the position encoding, and that its place prior
moves the answer between "left" and "right" prompts where GGF's single gate cannot."""

import pytest
import torch
from mmdet3d.registry import MODELS
from torch import nn

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.models import GatedGraphFusion, PlaceGatedFusion, TextFeatures
from t2r_plugin.models.text_fusion import bev_position_encoding
from t2r_plugin.testing import random_text_features

PCR = [0, -25.6, -3, 51.2, 25.6, 2]


def build(c: int = 8, ct: int = 16, **kw) -> PlaceGatedFusion:
    fusion = MODELS.build(
        dict(type='PlaceGatedFusion', in_channels=c, text_channels=ct, point_cloud_range=PCR, **kw)
    )
    fusion.init_weights()
    return fusion


def test_shapes_and_gradients_reach_every_parameter():
    fusion = build(num_priors=4, content_channels=6)
    assert isinstance(fusion, PlaceGatedFusion)
    # U starts at zero (PGF = GGF) and is the only prior weight with a gradient then
    loss = fusion(torch.randn(1, 8, 4, 4), random_text_features(1)).sum()
    loss.backward()
    assert fusion.w_prior.weight.grad.abs().sum() > 0 and not fusion.w_place.weight.grad.any()
    fusion.zero_grad()
    nn.init.normal_(fusion.w_prior.weight, std=0.1)  # as after the first steps
    x = torch.randn(3, 8, 10, 12, requires_grad=True)
    text = random_text_features(3)
    out = fusion(x, text)
    assert out.shape == x.shape
    out.square().mean().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    missing = [n for n, p in fusion.named_parameters() if p.grad is None or not p.grad.any()]
    assert not missing, missing
    # any grid: the encoding is built for the map's size (each stage covers the whole range)
    assert fusion(torch.randn(2, 8, 5, 7), random_text_features(2)).shape == (2, 8, 5, 7)


def test_position_encoding_rows_are_y_columns_are_x():
    enc = bev_position_encoding(4, 8, PCR, x_step=10.0, y_step=10.0)
    assert enc.shape[1:] == (4, 8)
    x, y = enc[0], enc[1]
    assert torch.all(x[:, 1:] > x[:, :-1]) and torch.allclose(x[1:], x[:-1])
    assert torch.all(y[1:] > y[:-1]) and torch.allclose(y[:, 1:], y[:, :-1])
    assert enc[1, 0, 0] < 0 < enc[1, -1, 0]  # row 0 is the right (y < 0), the last row the left
    steps = enc[4:]
    assert steps.shape[0] == 6 + 5  # x steps at 0, 10, ..., 50; y steps at -20, -10, ..., 20
    assert steps.min() >= 0 and steps.max() <= 1


def test_starts_as_ggf_and_reads_the_prompt():
    fusion = build().eval()
    x = torch.randn(2, 8, 6, 6)
    text = random_text_features(2)
    with torch.no_grad():
        out = fusion(x, text)
        g = fusion.graph_features(x)
        gate = fusion.w_text(fusion.sentence_vector(text)).sigmoid()[:, :, None, None]
        assert torch.allclose(out, g * gate + g)  # eq. (6): the priors start at zero
        # the priors' attention pooling ignores padding
        assert fusion.prompt_vector(text).shape == (2, 4 * 64)
        other = TextFeatures(text.tokens.flip(0), text.mask.flip(0), text.pooled.flip(0))
        assert not torch.allclose(out, fusion(x, other))


@pytest.mark.parametrize(
    'kw, match',
    [
        (dict(point_cloud_range=[0, 0, 0, 0, 1, 1]), 'point_cloud_range'),
        (dict(point_cloud_range=[0, 1, 2]), 'point_cloud_range'),
        (dict(num_priors=0), 'positive'),
        (dict(num_heads=0), 'positive'),
        (dict(y_step=0), 'positive'),
        (dict(text_pool='cls'), 'text_pool'),
    ],
)
def test_bad_arguments_are_clear_errors(kw, match):
    args = dict(in_channels=8, text_channels=16, point_cloud_range=PCR)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        PlaceGatedFusion(**args)


def _two_object_map(c: int = 8, h: int = 16, w: int = 16) -> torch.Tensor:
    """A BEV map with the same object twice: at row 12 (y = +9.6 m, left) and row 3 (right)."""
    x = torch.zeros(1, c, h, w)
    blob = torch.randn(c, 1, 1, generator=torch.Generator().manual_seed(0)).abs() + 0.5
    x[0, :, 12, 8] = blob[:, 0, 0]
    x[0, :, 3, 8] = blob[:, 0, 0]
    return x


def _prompts(ct: int = 16) -> TextFeatures:
    """Two prompts ("left", "right") with different sentence vectors."""
    tokens = torch.zeros(2, 2, ct)
    tokens[0, :, 0] = 1.0
    tokens[1, :, 1] = 1.0
    return TextFeatures(tokens, torch.ones(2, 2, dtype=torch.bool), tokens.mean(1))


def _fit(fusion: nn.Module, steps: int = 150) -> torch.Tensor:
    """Train ``fusion`` + a shared 1x1 heatmap conv: prompt 0 -> the left object, 1 -> the
    right one; returns the heatmap logits (2, H, W)."""
    torch.manual_seed(0)
    x = _two_object_map().expand(2, -1, -1, -1).contiguous()
    text = _prompts()
    head = nn.Conv2d(8, 1, 1)
    target = torch.zeros(2, 1, 16, 16)
    target[0, 0, 12, 8] = 1
    target[1, 0, 3, 8] = 1
    weight = torch.ones_like(target)
    weight[:, :, [12, 3], 8] = 50.0  # the two object cells dominate the loss
    params = list(fusion.parameters()) + list(head.parameters())
    opt = torch.optim.Adam(params, lr=0.02)
    fusion.train()
    for _ in range(steps):
        logits = head(fusion(x, text))
        loss = nn.functional.binary_cross_entropy_with_logits(logits, target, weight=weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
    fusion.eval()
    with torch.no_grad():
        return head(fusion(x, text))[:, 0]


def test_place_prior_moves_the_answer_between_left_and_right_prompts():
    logits = _fit(build(norm_cfg=dict(type='GN', num_groups=1)))
    left, right = (12, 8), (3, 8)
    assert logits[0][left] > logits[0][right] + 2.0  # "left": the left object
    assert logits[1][right] > logits[1][left] + 2.0  # "right": the right object


def test_ggf_cannot_move_the_answer_on_the_same_map():
    fusion = GatedGraphFusion(8, 16, norm_cfg=dict(type='GN', num_groups=1))
    fusion.init_weights()
    logits = _fit(fusion)
    left, right = (12, 8), (3, 8)
    # one gate vector per prompt on translation-equivariant features: both objects always get
    # the same score, whatever the prompt
    for k in range(2):
        assert logits[k][left] == pytest.approx(logits[k][right].item(), abs=1e-4)
