"""The stock detectors made text-conditioned by config train as shipped on Talk2Radar.

Each config of ``configs/text_conditioned/`` (mmdet3d's stock model base, text-conditioned in
``configs/text_conditioned/_base_/``, on the Talk2Radar dataset base) is run as a user runs it:
``RUNNERS.build`` on the config with ``--cfg-options``-style overrides only (the data root, two
iterations of two samples, validation of three samples at the end), on the session's synthetic
set; nothing of the model is changed, the grids are the shipped ones.
"""

import uuid
from pathlib import Path

import pytest
import torch
from mmengine.config import Config
from mmengine.registry import RUNNERS

import t2r_plugin.registration  # noqa: F401  (compat: spconv's CPU backward)
from t2r_plugin.models import TextConditionedMixin
from t2r_plugin.testing import single_thread
from tests import REPO

FOLDER = REPO / 'configs' / 'text_conditioned'
CONFIGS = sorted(p.name for p in FOLDER.glob('*_talk2radar-radar5.py'))
#: config prefix -> (stock detector class, the stock model config its model side inherits)
STOCK = {
    'pointpillars_hv_secfpn': ('VoxelNet', 'pointpillars_hv_secfpn_kitti.py'),
    'second_hv_secfpn': ('VoxelNet', 'second_hv_secfpn_kitti.py'),
    'centerpoint_pillar02_second_secfpn': (
        'CenterPoint',
        'centerpoint_pillar02_second_secfpn_nus.py',
    ),
    'centerpoint_voxel01_second_secfpn': (
        'CenterPoint',
        'centerpoint_voxel01_second_secfpn_nus.py',
    ),
}


def stock_of(name: str):
    return next(v for k, v in STOCK.items() if name.startswith(k + '_ggf'))


pytestmark = pytest.mark.slow


def short_run_options(root: str, work_dir: Path) -> dict:
    """What a user passes with ``--cfg-options`` for a smoke run of two iterations and a
    validation of three samples."""
    return {
        'data_root': root,
        'work_dir': str(work_dir),
        'experiment_name': f'tc_{uuid.uuid4().hex[:8]}',
        'train_cfg._delete_': True,
        'train_cfg.type': 'IterBasedTrainLoop',
        'train_cfg.max_iters': 2,
        'train_cfg.val_interval': 2,
        'param_scheduler': [],
        'train_dataloader.batch_size': 2,
        'train_dataloader.num_workers': 0,
        'train_dataloader.persistent_workers': False,
        'val_dataloader.num_workers': 0,
        'val_dataloader.dataset.indices': 3,  # 3 of the 12 samples: the metric has its own tests
        'val_dataloader.persistent_workers': False,
        'default_hooks.checkpoint.by_epoch': False,
        'default_hooks.checkpoint.interval': 2,
        'log_processor.by_epoch': False,
    }


def test_every_detector_has_a_talk2radar_config_on_its_stock_model():
    assert len(CONFIGS) == len(STOCK)
    for name in CONFIGS:
        _, stock = stock_of(name)
        side = FOLDER / '_base_' / (name.split('_4xb4')[0] + '_' + stock.rsplit('_', 1)[1])
        assert f"_base_ = ['mmdet3d::_base_/models/{stock}']" in side.read_text(), side


@pytest.mark.parametrize('name', CONFIGS)
def test_trains_and_validates_as_shipped(name, synthetic_set, tmp_path):
    cfg = Config.fromfile(str(FOLDER / name))
    assert cfg.model.detector_type == stock_of(name)[0]
    assert cfg.custom_imports.imports == ['t2r_plugin'] and cfg.default_scope == 'mmdet3d'
    cfg.merge_from_dict(short_run_options(synthetic_set.root, tmp_path))
    cfg.visualizer.pop('name', None)
    with single_thread():
        runner = RUNNERS.build(cfg)
        model = runner.model
        assert isinstance(model, TextConditionedMixin)
        before = [p.detach().clone() for p in model.text_fusion.parameters()]
        runner.train()
    assert all(
        not torch.equal(a, b) for a, b in zip(before, model.text_fusion.parameters(), strict=True)
    )
    scalars = runner.message_hub.log_scalars
    assert 'val/Talk2Radar/EAA/mAP_3d_R11' in scalars
    assert scalars['val/Talk2Radar/num_samples'].current() == len(runner.val_dataloader.dataset)
    assert (tmp_path / 'iter_2.pth').is_file()
