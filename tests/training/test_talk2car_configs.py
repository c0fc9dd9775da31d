"""configs/talk2car: every config builds with the paper's Talk2Car settings; T-RadarNet trains a
few iterations on a converted synthetic Talk2Car set and is scored by Talk2CarMetric.

The configs name ALBERT by its hub id; offline, the tests point them at the session's tiny
ALBERT (``tiny_albert``), as a user with a local copy would.
"""

import math

import pytest
import torch
from mmdet3d.registry import MODELS
from mmengine.config import Config
from mmengine.registry import RUNNERS

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.models.text_encoders import PAPER_TEXT_MODEL
from t2r_plugin.testing import crop_point_cloud_range, short_run, single_thread, use_text_model
from tests import REPO

CONFIGS = sorted((REPO / 'configs' / 'talk2car').glob('*.py'))
MAIN = (
    REPO
    / 'configs'
    / 'talk2car'
    / 't-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2car.py'
)
FUSIONS = {'ggf': 'GatedGraphFusion', 'hdp': 'HadamardFusion', 'mhca': 'CrossAttentionFusion'}


pytestmark = pytest.mark.usefixtures('mmdet3d_scope')


def test_the_paper_rows_have_configs():
    names = {p.name for p in CONFIGS}
    assert MAIN.name in names
    for fusion in FUSIONS:
        assert f'centerpoint_pillar016_second_secfpn_{fusion}_4xb4-cosine-80e_talk2car.py' in names


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
def test_config_has_the_talk2car_settings_and_builds(path, tiny_albert):
    cfg = Config.fromfile(str(path))
    assert cfg.runner_type == 'Talk2RadarRunner' and 't2r_plugin' in cfg.custom_imports.imports
    for split in ('train', 'val', 'test'):
        assert cfg[f'{split}_dataloader'].dataset.type == 'Talk2CarDataset'
    assert cfg.val_evaluator.type == cfg.test_evaluator.type == 'Talk2CarMetric'
    assert 'prompt' in cfg.test_pipeline[-1].meta_keys
    # "For Talk2Car, we set the initial learning rate as 1e-2 while other settings are kept the
    # same with Talk2Radar": AdamW, weight decay 5e-4, cosine over 80 epochs, ALBERT, 30 tokens
    assert cfg.optim_wrapper.optimizer.type == 'AdamW'
    assert cfg.optim_wrapper.optimizer.lr == 1e-2
    assert cfg.optim_wrapper.optimizer.weight_decay == 5e-4
    (cosine,) = cfg.param_scheduler
    assert cosine.type == 'CosineAnnealingLR' and cosine.T_max == 80
    assert math.isclose(cosine.eta_min, 1e-6)
    assert cfg.train_cfg.max_epochs == 80 and cfg.train_dataloader.batch_size == 4
    enc = cfg.model.text_encoder
    assert enc.model_name_or_path == PAPER_TEXT_MODEL and enc.max_length == 30 and enc.frozen
    fusion = path.name.split('_')[4]
    assert cfg.model.fusion.stage.type == FUSIONS[fusion]
    assert cfg.model.data_preprocessor.voxel_layer.max_num_points == 32  # LiDAR: N = 32
    assert cfg.model.data_preprocessor.voxel_layer.voxel_size[:2] == [0.16, 0.16]
    assert cfg.model.pts_voxel_encoder.in_channels == cfg.num_point_features == 5
    use_text_model(cfg, tiny_albert)
    with single_thread():
        model = MODELS.build(cfg.model)
    assert sum(p.numel() for p in model.text_fusion.parameters()) > 0


@pytest.mark.slow
def test_t_radarnet_trains_and_evaluates_on_talk2car(
    tmp_path, tiny_albert, talk2car_set, talk2car_infos
):
    dataset = talk2car_set
    cfg = use_text_model(Config.fromfile(str(MAIN)), tiny_albert)
    # For CPU speed, 0.32 m pillars over 25.6 x 25.6 m ahead (80 x 80); the synthetic referents
    # stand 8 to 40 m ahead: the ones inside count for the loss, every one for the metric.
    model = cfg.model
    pillar = [0.32, 0.32, model.data_preprocessor.voxel_layer.voxel_size[2]]
    for part in (model.data_preprocessor.voxel_layer, model.pts_voxel_encoder, model.train_cfg.pts):
        part.voxel_size = pillar
    model.pts_bbox_head.bbox_coder.voxel_size = model.test_cfg.pts.voxel_size = pillar[:2]
    crop_point_cloud_range(model, (-12.8, 0.0, 12.8, 25.6), fast_test=True)
    cfg.model.pts_bbox_head.separate_head.dcn_config.type = 'DCNTorch'
    short_run(cfg, dataset.root, tmp_path / 'work', iters=3)  # one data_root key
    with single_thread():
        runner = RUNNERS.build(cfg)
        runner.train()
        losses = runner.message_hub.get_scalar('train/loss').data[0]
        metrics = runner.test()
    assert all(math.isfinite(v) for v in losses)
    keys = [f'Talk2Car/{k}_{m}_{s}' for k in ('BEV', '3D') for m in ('AP', 'Acc') for s in 'AB']
    assert all(0.0 <= metrics[k] <= 100.0 for k in keys)
    assert metrics['Talk2Car/num_commands'] == 6.0  # the val split, also for `mim test`
    assert torch.isfinite(torch.tensor([metrics[k] for k in keys])).all()
