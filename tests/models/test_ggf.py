"""Gated Graph Fusion: eqs. (3)-(6), its ablation flags and the multi-stage wrapper."""

import pytest
import torch
from mmdet3d.registry import MODELS

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.models import (
    GatedGraphFusion,
    MultiStageFusion,
    masked_max_pool,
    max_relative_aggregate,
)
from t2r_plugin.testing import random_text_features, with_new_padding


def build(**kw):
    return MODELS.build(dict(type='GatedGraphFusion', in_channels=8, text_channels=16, **kw))


def test_registered_and_importable():
    assert MODELS.get('GatedGraphFusion') is GatedGraphFusion
    assert MODELS.get('MultiStageFusion') is MultiStageFusion


def test_gating_residual_form():
    # F_R|T = F_G * sigmoid(t W_T) + F_G: the output is F_G scaled by a factor in (1, 2) that
    # depends on the channel and the prompt only.
    ggf = build().eval()
    x = torch.randn(2, 8, 12, 10)
    text = random_text_features(2)
    with torch.no_grad():
        out = ggf(x, text)
        g = ggf.graph_features(x)
    gate = torch.sigmoid(ggf.w_text(masked_max_pool(text.tokens, text.mask)))
    assert torch.allclose(out, g * (1 + gate[:, :, None, None]), atol=1e-6)
    ratio = out[g.abs() > 1e-3] / g[g.abs() > 1e-3]
    assert float(ratio.min()) > 1 and float(ratio.max()) < 2


def test_graph_features_see_exactly_the_shift_neighbourhood():
    # With only 1x1 convolutions around the Max-Relative aggregation, cell (0, 0) depends on
    # cells reached by shifts of k along H and along W, and on nothing else.
    k = 2
    ggf = build(k=k).eval()
    x = torch.randn(1, 8, 8, 8)
    base = ggf.graph_features(x)[0, :, 0, 0]

    def poked(i, j):
        y = x.clone()
        y[0, :, i, j] -= 50.0  # becomes the neighbourhood minimum if it is a neighbour
        return ggf.graph_features(y)[0, :, 0, 0]

    for i, j in [(2, 0), (4, 0), (6, 0), (0, 2), (0, 6)]:  # (0 - s) mod 8 for s = 2, 4, 6
        assert not torch.allclose(poked(i, j), base), (i, j)
    for i, j in [(1, 0), (3, 0), (0, 1), (0, 5), (1, 1), (2, 2), (4, 6)]:
        assert torch.allclose(poked(i, j), base), (i, j)


def test_uses_the_shared_aggregation(monkeypatch):
    calls = []
    import t2r_plugin.models.text_fusion.ggf as ggf_mod

    monkeypatch.setattr(
        ggf_mod,
        'max_relative_aggregate',
        lambda x, k: calls.append(k) or max_relative_aggregate(x, k),
    )
    build(k=3)(torch.randn(1, 8, 6, 6), random_text_features(1))
    assert calls == [3]


def test_padding_tokens_do_not_matter_and_prompts_do():
    ggf = build().eval()
    x = torch.randn(3, 8, 6, 7)
    text = random_text_features(3)
    out = ggf(x, text)
    assert torch.equal(out, ggf(x, with_new_padding(text)))
    other = random_text_features(3, seed=5)
    assert not torch.allclose(out, ggf(x, other))


def test_ablation_flags():
    x = torch.randn(2, 8, 6, 6)
    text = random_text_features(2)
    torch.manual_seed(0)
    conv = build(graph='conv').eval()
    assert conv.w_agg.conv.kernel_size == (3, 3)
    # GConv -> Conv: a cell now depends on its 3x3 window, not on the shift neighbours.
    y = x.clone()
    y[0, :, 1, 1] += 10
    assert not torch.allclose(
        conv.graph_features(y)[0, :, 0, 0], conv.graph_features(x)[0, :, 0, 0]
    )
    # MaxPool -> AvgPool over the valid tokens
    avg = build(text_pool='avg').eval()
    maxp = build(text_pool='max').eval()
    maxp.load_state_dict(avg.state_dict())
    assert not torch.allclose(avg(x, text), maxp(x, text))
    assert torch.equal(avg(x, with_new_padding(text)), avg(x, text))
    with pytest.raises(ValueError, match='graph must be'):
        build(graph='gat')
    with pytest.raises(ValueError, match='text_pool'):
        build(text_pool='sum')


def test_gradients_reach_every_weight_and_the_input():
    ggf = build().train()
    x = torch.randn(2, 8, 6, 6, requires_grad=True)
    ggf(x, random_text_features(2)).square().mean().backward()
    assert x.grad is not None and float(x.grad.abs().sum()) > 0
    for name, p in ggf.named_parameters():
        assert p.grad is not None and float(p.grad.abs().sum()) > 0, name


def test_multi_stage_wrapper_fuses_all_three_stages():
    fusion = MODELS.build(
        dict(
            type='MultiStageFusion',
            stage=dict(type='GatedGraphFusion'),
            in_channels=[8, 16, 32],
            text_channels=16,
        )
    ).eval()
    feats = [torch.randn(2, 8, 20, 20), torch.randn(2, 16, 10, 10), torch.randn(2, 32, 5, 5)]
    text = random_text_features(2)
    out = fusion(feats, text)
    assert [o.shape for o in out] == [f.shape for f in feats]
    assert all(not torch.allclose(o, f) for o, f in zip(out, feats, strict=True))
    for i in range(3):
        assert torch.allclose(out[i], fusion.fusions[i](feats[i], text))

    partial = MultiStageFusion(
        stage=dict(type='GatedGraphFusion'), in_channels=[8, 16, 32], text_channels=16, stages=[1]
    )
    out = partial(feats, text)
    assert out[0] is feats[0] and out[2] is feats[2] and out[1].shape == feats[1].shape


def test_clear_errors():
    ggf = build()
    with pytest.raises(ValueError, match=r'\(B, 8, H, W\)'):
        ggf(torch.randn(2, 9, 4, 4), random_text_features(2))
    with pytest.raises(ValueError, match='2 BEV maps but 3 prompts'):
        ggf(torch.randn(2, 8, 4, 4), random_text_features(3))
    with pytest.raises(ValueError, match=r'\(B, L, 16\)'):
        ggf(torch.randn(2, 8, 4, 4), random_text_features(2, channels=4))
    fusion = MultiStageFusion(
        stage=dict(type='GatedGraphFusion'), in_channels=[8, 16], text_channels=16
    )
    with pytest.raises(ValueError, match='built for 2 backbone outputs, got 1'):
        fusion([torch.randn(1, 8, 4, 4)], random_text_features(1))
    with pytest.raises(ValueError, match='out of range'):
        MultiStageFusion(
            stage=dict(type='GatedGraphFusion'), in_channels=[8], text_channels=4, stages=[1]
        )
