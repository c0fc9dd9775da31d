"""configs/vod/: the VoD authors' radar baseline settings, and each config training and
evaluating as shipped on synthetic data laid out as the VoD release (``t2r synth
--no-prompts``, ``t2r create-data --no-prompts``)."""

import math
import re
from pathlib import Path

import pytest
from mmengine import load as mmengine_load
from mmengine.config import Config

from t2r_plugin.datasets.vod_converter import create_info_files
from t2r_plugin.testing import train_and_validate_briefly
from tests import REPO

CONFIGS = {
    'pointpillars-radar5': 'configs/vod/pointpillars_hv_secfpn_4xb4-cosine-80e_vod-radar5.py',
    'pointpillars-lidar': 'configs/vod/pointpillars_hv_secfpn_4xb4-cosine-80e_vod-lidar.py',
    'centerpoint-radar5': (
        'configs/vod/centerpoint_pillar016_second_secfpn_4xb4-cosine-80e_vod-radar5.py'
    ),
}
#: The text-blind floor of the Talk2Radar benchmark: trained on VoD, evaluated on prompts.
NO_TEXT = 'configs/vod/pointpillars_hv_secfpn_no-text_4xb4-cosine-80e_talk2radar-radar5.py'
#: LiDAR + Radar5 in one cloud (issue 21); trained in tests/datasets/test_multi_sensor_vod.py
#: on the two-sensor conversion it names.
EARLY_FUSION = 'configs/vod/pointpillars_hv_secfpn_early-fusion_4xb4-cosine-80e_vod-lidar-radar5.py'
#: mmdet3d's naming convention as configs/README.md has it.
NAME = re.compile(
    r'^[a-z0-9-]+_[a-z0-9]+(_[a-z0-9-]+)*_\d+xb\d+-[a-z0-9-]+_(vod|talk2radar)'
    r'-(radar5|lidar|lidar-radar5)\.py$'
)


def load(name):
    return Config.fromfile(str(REPO / CONFIGS[name]))


def voxel_encoder(cfg):
    return cfg.model.get('voxel_encoder') or cfg.model.pts_voxel_encoder


def test_every_vod_config_is_listed_and_named_by_the_convention():
    shipped = sorted(p.name for p in (REPO / 'configs/vod').glob('*.py'))
    assert shipped == sorted(Path(p).name for p in [*CONFIGS.values(), NO_TEXT, EARLY_FUSION])
    for name in shipped:
        assert NAME.match(name), name


@pytest.mark.parametrize('name', list(CONFIGS))
def test_vod_radar_baseline_settings(name):
    cfg = load(name)
    radar = name.endswith('radar5')
    assert cfg.point_cloud_range == [0, -25.6, -3, 51.2, 25.6, 2]
    voxel_layer = cfg.model.data_preprocessor.voxel_layer
    assert voxel_layer.voxel_size == [0.16, 0.16, 5]  # 0.16 m pillars, 5 m tall
    assert voxel_layer.point_cloud_range == cfg.point_cloud_range
    assert voxel_layer.max_num_points == (10 if radar else 32)
    features = ['x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time']
    assert cfg.point_features == (features if radar else ['x', 'y', 'z', 'reflectance'])
    assert voxel_encoder(cfg).in_channels == len(cfg.point_features)
    types = [t['type'] for t in cfg.train_pipeline]
    # points restricted to the camera field of view, before the augmentations
    assert types.index('CameraFOVFilter') < types.index('RandomFlip3D')
    assert 'CameraFOVFilter' in [t['type'] for t in cfg.test_pipeline]
    flip = cfg.train_pipeline[types.index('RandomFlip3D')]
    assert flip.flip_ratio_bev_horizontal == 0.5 and not flip.get('flip_ratio_bev_vertical')
    rot_scale = cfg.train_pipeline[types.index('GlobalRotScaleTrans')]
    assert rot_scale.rot_range == [0, 0] and rot_scale.scale_ratio_range == [0.95, 1.05]
    assert rot_scale.translation_std == [0, 0, 0]
    assert cfg.train_dataloader.dataset.type == 'VoDDataset'
    assert cfg.train_dataloader.dataset.ann_file == cfg.sensor + '/vod_infos_train.pkl'
    assert cfg.val_evaluator.type == 'VoDMetric' and cfg.test_evaluator.type == 'VoDMetric'
    # VoD's test labels are private: `mim test` evaluates the validation split
    assert cfg.test_dataloader.dataset.ann_file == cfg.sensor + '/vod_infos_val.pkl'


def test_each_model_base_inherits_the_stock_mmdet3d_model():
    for base, stock in (
        ('pointpillars_hv_secfpn_vod.py', 'mmdet3d::_base_/models/pointpillars_hv_secfpn_kitti.py'),
        (
            'centerpoint_pillar016_second_secfpn_vod.py',
            'mmdet3d::_base_/models/centerpoint_pillar02_second_secfpn_nus.py',
        ),
    ):
        text = (REPO / 'configs/_base_/models' / base).read_text()
        assert f"'{stock}'" in text and "'../datasets/vod.py'" in text
    assert load('pointpillars-radar5').model.type == 'VoxelNet'
    centerpoint = load('centerpoint-radar5').model
    assert centerpoint.type == 'CenterPoint'
    assert [t.class_names for t in centerpoint.pts_bbox_head.tasks] == [
        ['Pedestrian'],
        ['Cyclist'],
        ['Car'],
    ]


@pytest.mark.slow
@pytest.mark.parametrize('name', list(CONFIGS))
def test_config_trains_and_evaluates_on_the_vod_layout(name, vod_set, tmp_path):
    """The shipped config with only the data root, a 2-iteration loop and no loader workers
    changed: training steps, then VoDMetric on the validation frames."""
    data = vod_set
    if name.endswith('lidar'):  # the shared set has the radar's infos only
        data = vod_set.copy_to(tmp_path / 'vod')
        create_info_files(data.root, 'lidar', str(Path(data.root) / 'lidar'), with_prompts=False)
    cfg = load(name)
    cfg.data_root = data.root + '/'
    runner = train_and_validate_briefly(cfg, tmp_path / 'work', name)
    losses = runner.message_hub.get_scalar('train/loss').data[0]
    assert len(losses) == 2 and all(math.isfinite(v) for v in losses)
    figures = {
        k[len('val/') :]: v
        for k, v in runner.message_hub.log_scalars.items()
        if k.startswith('val/')
    }
    for area in ('EAA', 'DCA'):
        for key in ('mAP_3d', 'mAP_bev', 'mAP_2d', 'mAOS'):
            for r in ('R11', 'R40'):
                value = figures[f'VoD/{area}/{key}_{r}'].current()
                assert 0 <= value <= 100
    assert figures['VoD/num_samples'].current() == len(data.split_ids('val'))
    assert figures['VoD/EAA/Car_num_gt'].current() > 0


@pytest.mark.slow
def test_no_text_floor_trains_on_vod_and_evaluates_talk2radar_prompts(
    vod_set, synthetic_set, tmp_path
):
    """The same scenes: trained on every object of the VoD layout, evaluated with
    Talk2RadarMetric on the Talk2Radar validation prompts of those scenes."""
    cfg = Config.fromfile(str(REPO / NO_TEXT))
    assert cfg.train_dataloader.dataset.type == 'VoDDataset'
    assert cfg.val_dataloader.dataset.type == 'Talk2RadarDataset'
    assert cfg.val_evaluator == dict(type='Talk2RadarMetric')
    cfg.data_root = vod_set.root + '/'
    cfg.val_dataloader.dataset.data_root = synthetic_set.root + '/'
    runner = train_and_validate_briefly(cfg, tmp_path / 'work', 'no-text')
    scalars = runner.message_hub.log_scalars
    prompts = len(mmengine_load(synthetic_set.infos['val'])['data_list'])
    assert scalars['val/Talk2Radar/num_samples'].current() == prompts
    for key in ('EAA/mAP_3d_R11', 'DCA/mAP_3d_R11', 'EAA/prompt_motion/num_samples'):
        assert f'val/Talk2Radar/{key}' in scalars
