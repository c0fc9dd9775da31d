"""``fuse_at='backbone_input'``: the prompt conditions the BEV map a backbone receives.

For detectors whose backbone returns no BEV stages (mmdet3d's CenterFormer returns its
transformer's centre queries); checked here on PointPillars, whose backbone input is the
pillar scatter's map.
"""

import pytest
import torch
from mmdet3d.registry import MODELS
from mmengine.config import Config
from mmengine.dataset import pseudo_collate
from mmengine.registry import init_default_scope

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.testing import (
    assert_same_detections,
    crop_point_cloud_range,
    point_cloud_range,
    synthetic_frame,
)
from tests import REPO
from tests.models._text_detectors import CROPS, PROMPTS, TEXT_CONFIGS


@pytest.fixture(scope='module')
def model_cfg():
    init_default_scope('mmdet3d')
    cfg = Config.fromfile(str(REPO / TEXT_CONFIGS['pointpillars'])).model
    crop_point_cloud_range(cfg, CROPS['pointpillars'], fast_test=True)
    cfg.fuse_at = 'backbone_input'
    return cfg


def frame(cfg, prompt, seed=0):
    points, sample = synthetic_frame(point_cloud_range(cfg), 7, prompt=prompt, seed=seed)
    return dict(inputs=dict(points=points), data_samples=sample)


def test_the_backbone_receives_a_prompt_conditioned_map(model_cfg):
    torch.manual_seed(0)
    model = MODELS.build(model_cfg)
    model.init_weights()
    model.eval()
    assert model.text_fusion.in_channels == [model_cfg.backbone.in_channels]  # from the backbone
    seen = []
    hook = model.backbone.register_forward_pre_hook(lambda m, args: seen.append(args[0]))
    with torch.no_grad():
        for prompt in PROMPTS[:2]:
            model.test_step(pseudo_collate([frame(model_cfg, prompt)]))
        scatter = []
        h2 = model.middle_encoder.register_forward_hook(lambda m, a, out: scatter.append(out))
        model.test_step(pseudo_collate([frame(model_cfg, PROMPTS[0])]))
        h2.remove()
    hook.remove()
    # pre-hooks run in registration order: the map seen here is the fused one
    assert seen[0].shape == scatter[0].shape
    assert not torch.allclose(seen[0], seen[1])  # another prompt, another map
    assert torch.allclose(seen[0], seen[2])  # the same prompt, the same map
    assert not torch.allclose(seen[2], scatter[0])  # fused, not the scatter's map itself


def test_k_prompts_of_one_frame_equal_k_single_runs(model_cfg):
    torch.manual_seed(0)
    model = MODELS.build(model_cfg)
    model.init_weights()
    model.eval()
    data = frame(model_cfg, PROMPTS[0])
    multi = model.predict_prompts(pseudo_collate([data]), PROMPTS)
    for prompt, got in zip(PROMPTS, multi, strict=True):
        with torch.no_grad():
            (want,) = model.test_step(pseudo_collate([frame(model_cfg, prompt)]))
        assert got.metainfo['prompt'] == prompt
        assert_same_detections(got.pred_instances_3d, want.pred_instances_3d)


def test_bad_fuse_at_and_missing_channels(model_cfg):
    with pytest.raises(ValueError, match='fuse_at must be one of'):
        MODELS.build(dict(model_cfg, fuse_at='neck'))
    no_channels = Config(dict(model_cfg)).copy()
    no_channels.backbone.pop('in_channels')
    with pytest.raises(ValueError, match='backbone config has no in_channels'):
        MODELS.build(no_channels)
