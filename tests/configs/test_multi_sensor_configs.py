"""The LiDAR + Radar5 T-RadarNet configs (projects/T-RadarNet/configs/multi_sensor/).

Each builds the model it says; each ``_minilm_`` (offline) config trains one iteration (a batch
of two) and validates, writing a picture per validation sample, on the synthetic release
converted with ``t2r create-data --sensors radar_5frames,lidar`` (the data it names:
``lidar-radar5/talk2radar_infos_*.pkl`` under the data root), as shipped apart from a
one-iteration schedule, no workers, the visualization hook drawing and mmcv's DCN for speed.
The paper variants differ from those only in the text encoder (ALBERT, not downloadable
here).
"""

import shutil
import uuid
from pathlib import Path

import pytest
from mmdet3d.registry import MODELS
from mmengine.config import Config
from mmengine.registry import RUNNERS, init_default_scope

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.datasets.multi_sensor_converter import create_multi_sensor_info_files
from t2r_plugin.testing import short_run, single_thread

REPO = Path(__file__).resolve().parents[2]
FOLDER = REPO / 'projects/T-RadarNet/configs/multi_sensor'
NAME = 't-radarnet_pillar016_second_dfpn_ggf{}_{}_4xb4-cosine-80e_talk2radar-lidar-radar5.py'
KINDS = {
    'text-routed': ('MultiSensorTextConditionedCenterPoint', 'TextRoutedSensorFusion'),
    'concat': ('MultiSensorTextConditionedCenterPoint', 'ConcatConvSensorFusion'),
    'early-fusion': ('TextConditionedCenterPoint', None),
}


def config(kind, minilm=True):
    return Config.fromfile(str(FOLDER / NAME.format('_minilm' if minilm else '', kind)))


def test_the_folder_holds_exactly_these_configs():
    want = {NAME.format(m, k) for k in KINDS for m in ('', '_minilm')}
    assert {p.name for p in FOLDER.glob('*.py')} == want


@pytest.mark.parametrize('kind', list(KINDS))
def test_each_config_builds_its_model(kind):
    init_default_scope('mmdet3d')
    cls, fusion = KINDS[kind]
    paper, offline = config(kind, minilm=False), config(kind)
    assert paper.model.text_encoder.model_name_or_path == 'albert/albert-base-v2'
    assert offline.model.text_encoder.model_name_or_path is None
    assert offline.train_dataloader.dataset.ann_file == 'lidar-radar5/talk2radar_infos_train.pkl'
    model = MODELS.build(offline.model)
    assert type(model).__name__ == cls
    # PillarFeatureNet's first layer takes the point features + 6 pillar offsets
    width = model.pts_voxel_encoder.pfn_layers[0].linear.in_features
    if fusion is None:  # one flagged cloud of 10 features into the stock branch
        assert offline.model.pts_voxel_encoder.in_channels == 10 and width == 16
    else:
        assert type(model.sensor_fusion).__name__ == fusion
        assert model.sensor_names == ['radar', 'lidar']
        assert offline.model.pts_voxel_encoder.in_channels == 7 and width == 13
        lidar = model.sensor_branches['lidar']['voxel_encoder']
        assert lidar.pfn_layers[0].linear.in_features == 4 + 6
        assert model.sensor_dropout == {'radar': 0.1, 'lidar': 0.1}


@pytest.fixture(scope='module')
def converted_release(release_root, tmp_path_factory):
    root = tmp_path_factory.mktemp('lidar_radar5') / 'talk2radar'
    shutil.copytree(release_root.root, root)
    create_multi_sensor_info_files(
        str(root), ['radar_5frames', 'lidar'], str(root / 'lidar-radar5'), log=lambda m: None
    )
    return root


@pytest.mark.slow
@pytest.mark.parametrize('kind', list(KINDS))
def test_each_offline_config_trains_and_validates_on_the_data_it_names(
    kind, converted_release, tmp_path
):
    cfg = short_run(config(kind), str(converted_release), tmp_path / 'work', iters=1)
    cfg.experiment_name = f'{kind}_{uuid.uuid4().hex[:8]}'
    cfg.model.pts_bbox_head.separate_head.dcn_config.type = 'DCNTorch'
    cfg.val_dataloader.dataset.indices = 2
    cfg.visualizer.pop('name', None)
    # the validation pictures, as a run with the hook's draw=True writes them
    cfg.default_hooks.visualization = dict(
        type='Det3DVisualizationHook', vis_task='lidar_det', draw=True, interval=1
    )
    with single_thread():
        runner = RUNNERS.build(cfg)
        runner.train()
        metrics = runner.val()
    assert metrics['Talk2Radar/num_samples'] == 2
    assert 'Talk2Radar/EAA/mAP_3d_R11' in metrics
    pictures = sorted(Path(runner.log_dir, 'vis_data', 'vis_image').glob('*.png'))
    assert len(pictures) == 2, pictures  # one per validation sample, named by its prompt id
    log = Path(runner.log_dir, Path(runner.log_dir).name + '.log').read_text()
    if KINDS[kind][1] is not None:  # the loss log says which sensors each batch used
        assert 'used_radar' in log and 'used_lidar' in log
