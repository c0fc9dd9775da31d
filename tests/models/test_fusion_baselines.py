"""The paper's comparison fusions: HadamardFusion (HDP) and CrossAttentionFusion (MHCA)."""

import pytest
import torch
from mmdet3d.registry import MODELS

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.models import CrossAttentionFusion, HadamardFusion, TextFeatures
from t2r_plugin.testing import random_text_features, with_new_padding


def test_hadamard_is_a_per_channel_product_with_the_sentence_vector():
    hdp = MODELS.build(dict(type='HadamardFusion', in_channels=8, text_channels=16)).eval()
    assert isinstance(hdp, HadamardFusion)
    x = torch.randn(2, 8, 5, 6)
    text = random_text_features(2)
    with torch.no_grad():
        out = hdp(x, text)
        want = hdp.out_conv(x * hdp.w_text(text.pooled)[:, :, None, None])
    assert out.shape == x.shape
    assert torch.allclose(out, want)
    # the text enters through the pooled vector only (default), token padding is irrelevant
    assert torch.equal(out, hdp(x, with_new_padding(text)))
    other = TextFeatures(text.tokens, text.mask, torch.randn(2, 16))
    assert not torch.allclose(out, hdp(x, other))


def test_hadamard_pooling_choice():
    hdp = HadamardFusion(8, 16, text_pool='max').eval()
    x = torch.randn(1, 8, 3, 3)
    text = random_text_features(1)
    swapped = TextFeatures(text.tokens, text.mask, torch.randn(1, 16))
    assert torch.equal(hdp(x, text), hdp(x, swapped))  # 'max' ignores the pooled vector
    with pytest.raises(ValueError, match='text_pool'):
        HadamardFusion(8, 16, text_pool='cls')


def test_cross_attention_masks_padding_and_attends_per_cell():
    mhca = MODELS.build(
        dict(type='CrossAttentionFusion', in_channels=8, text_channels=16, num_heads=2)
    ).eval()
    assert isinstance(mhca, CrossAttentionFusion)
    x = torch.randn(3, 8, 4, 5)
    text = random_text_features(3)
    with torch.no_grad():
        out = mhca(x, text)
        assert out.shape == x.shape
        # padded tokens are never attended to
        assert torch.allclose(out, mhca(x, with_new_padding(text)), atol=1e-6)
        # valid tokens are
        changed = TextFeatures(text.tokens + text.mask[..., None] * 1.0, text.mask, text.pooled)
        assert not torch.allclose(out, mhca(x, changed))
        # each BEV cell is an independent query: moving one cell does not change the others
        y = x.clone()
        y[:, :, 0, 0] += 5
        other = mhca(y, text)
        assert not torch.allclose(other[:, :, 0, 0], out[:, :, 0, 0])
        assert torch.allclose(other[:, :, 1:], out[:, :, 1:], atol=1e-6)


def test_cross_attention_single_valid_token_equals_its_value():
    # With one valid token softmax puts all weight on it: the attention output is that
    # token's value projection, whatever the query.
    mhca = CrossAttentionFusion(8, 16, num_heads=1).eval()
    text = random_text_features(1, length=4)
    text = TextFeatures(text.tokens, torch.tensor([[True, False, False, False]]), text.pooled)
    x = torch.randn(1, 8, 2, 3)
    with torch.no_grad():
        w_v = mhca.attn.v_proj_weight
        b_v = mhca.attn.in_proj_bias[2 * 8 :]  # q, k, v biases are stacked
        value = text.tokens[0, 0] @ w_v.T + b_v
        attended = mhca.attn.out_proj(value)
        want = mhca.norm(x.flatten(2).transpose(1, 2) + attended)
        want = want.transpose(1, 2).reshape(1, 8, 2, 3)
        assert torch.allclose(mhca(x, text), want, atol=1e-5)


def test_baselines_train_inside_the_multi_stage_wrapper():
    for stage in (dict(type='HadamardFusion'), dict(type='CrossAttentionFusion', num_heads=4)):
        fusion = MODELS.build(
            dict(type='MultiStageFusion', stage=stage, in_channels=[8, 16], text_channels=16)
        )
        feats = [torch.randn(2, 8, 6, 6, requires_grad=True), torch.randn(2, 16, 3, 3)]
        out = fusion(feats, random_text_features(2))
        sum(o.square().mean() for o in out).backward()
        assert feats[0].grad is not None
        assert all(p.grad is not None for p in fusion.parameters())


def test_clear_errors():
    with pytest.raises(ValueError, match='not divisible by num_heads'):
        CrossAttentionFusion(10, 16, num_heads=4)
    with pytest.raises(ValueError, match='2 BEV maps but 1 prompts'):
        HadamardFusion(8, 16)(torch.randn(2, 8, 3, 3), random_text_features(1))
    with pytest.raises(ValueError, match=r'\(B, 8, H, W\)'):
        CrossAttentionFusion(8, 16, num_heads=2)(torch.randn(2, 4, 3, 3), random_text_features(2))


def test_contributing_swap_example_replaces_the_ggf_stage(tmp_path):
    """CONTRIBUTING's "swap the fusion module" config, as written (its base made absolute)."""
    from pathlib import Path

    from mmengine.config import Config

    repo = Path(__file__).resolve().parents[2]
    text = (repo / 'CONTRIBUTING.md').read_text()
    block = text[text.index('replace the stage\n') :].split('```python\n', 1)[1].split('```')[0]
    example = '\n'.join(line[3:] if line.startswith('   ') else line for line in block.split('\n'))
    assert '_delete_=True' in example
    base = example.split("_base_ = ['", 1)[1].split("'", 1)[0]
    path = tmp_path / 'my_hdp.py'
    path.write_text(example.replace(base, str(repo / base)))
    cfg = Config.fromfile(str(path))
    assert dict(cfg.model.fusion.stage) == dict(type='HadamardFusion')
    sizes = dict(in_channels=[64, 128, 256], text_channels=384)  # what the detector passes
    fusion = MODELS.build(dict(cfg.model.fusion, **sizes))  # builds: no GGF keys left over
    assert all(isinstance(f, HadamardFusion) for f in fusion.fusions)
    # without _delete_ the stage keeps GGF's keys, and building fails on them
    path.write_text(example.replace(base, str(repo / base)).replace('_delete_=True, ', ''))
    with pytest.raises(TypeError, match="unexpected keyword argument 'k'"):
        MODELS.build(dict(Config.fromfile(str(path)).model.fusion, **sizes))
