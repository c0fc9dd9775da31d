"""BaseFusion: the per-stage fusion interface (input checks, sentence vector) a new fusion
module gets by subclassing it."""

import pytest
import torch
from mmdet3d.registry import MODELS
from torch import nn

from t2r_plugin.models import (
    CrossAttentionFusion,
    GatedGraphFusion,
    HadamardFusion,
    masked_max_pool,
    masked_mean_pool,
)
from t2r_plugin.models.text_fusion import BaseFusion
from t2r_plugin.testing import random_text_features


class ScaleBySentence(BaseFusion):
    """A minimal fusion: every channel scaled by the projected sentence vector."""

    def __init__(self, in_channels, text_channels, text_pool='max', init_cfg=None):
        super().__init__(in_channels, text_channels, text_pool, init_cfg)
        self.proj = nn.Linear(text_channels, in_channels)

    def fuse(self, x, text):
        return x * self.proj(self.sentence_vector(text))[:, :, None, None]


def test_a_subclass_fuses_and_trains_inside_the_multi_stage_wrapper():
    fusion = MODELS.build(
        dict(
            type='MultiStageFusion',
            stage=dict(type=ScaleBySentence),
            in_channels=[8, 16],
            text_channels=16,
        )
    )
    feats = [torch.randn(2, 8, 6, 6, requires_grad=True), torch.randn(2, 16, 3, 3)]
    text = random_text_features(2)
    out = fusion(feats, text)
    assert [o.shape for o in out] == [f.shape for f in feats]
    scale = fusion.fusions[0].proj(masked_max_pool(text.tokens, text.mask))
    torch.testing.assert_close(out[0], feats[0] * scale[:, :, None, None])
    sum(o.square().mean() for o in out).backward()
    assert all(p.grad is not None for p in fusion.parameters())


def test_a_subclass_inherits_the_input_checks():
    fusion = ScaleBySentence(8, 16)
    with pytest.raises(ValueError, match=r'ScaleBySentence: expected BEV features \(B, 8, H, W\)'):
        fusion(torch.randn(2, 4, 3, 3), random_text_features(2))
    with pytest.raises(ValueError, match=r'ScaleBySentence: expected text tokens \(B, L, 16\)'):
        fusion(torch.randn(2, 8, 3, 3), random_text_features(2, channels=12))
    with pytest.raises(ValueError, match='ScaleBySentence: 2 BEV maps but 3 prompts'):
        fusion(torch.randn(2, 8, 3, 3), random_text_features(3))
    with pytest.raises(ValueError, match="ScaleBySentence: text_pool must be one of .* 'cls'"):
        ScaleBySentence(8, 16, text_pool='cls')


@pytest.mark.parametrize('mode', ['max', 'avg', 'pooled'])
def test_sentence_vector_modes(mode):
    text = random_text_features(3)
    want = {
        'max': masked_max_pool(text.tokens, text.mask),
        'avg': masked_mean_pool(text.tokens, text.mask),
        'pooled': text.pooled,
    }[mode]
    torch.testing.assert_close(ScaleBySentence(8, 16, text_pool=mode).sentence_vector(text), want)


@pytest.mark.parametrize('cls', [GatedGraphFusion, HadamardFusion, CrossAttentionFusion])
def test_the_paper_fusions_share_the_interface(cls):
    fusion = cls(8, 16, **({'num_heads': 2} if cls is CrossAttentionFusion else {}))
    assert isinstance(fusion, BaseFusion)
    with pytest.raises(ValueError, match=f'{cls.__name__}: 2 BEV maps but 1 prompts'):
        fusion(torch.randn(2, 8, 4, 4), random_text_features(1))
