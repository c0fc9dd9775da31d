"""What the inference tests share: the demo config, one frame of the synthetic set, the
inferencer and checkpoints of the demo T-RadarNet with initialised weights (the plumbing, not
the answers).

Session-scoped (made once per pytest process, i.e. per xdist worker, not once per module of
this folder): the checkpoints are files nobody writes to, the inferencer and the frame are only
read.
"""

from pathlib import Path

import pytest

from t2r_plugin.config_files import DEMO_CONFIG, config_file

#: The demo T-RadarNet config.
CONFIG = str(config_file(DEMO_CONFIG))
CLASSES = ('Pedestrian', 'Cyclist', 'Car')


@pytest.fixture(scope='session')
def frame(synthetic_set) -> dict:
    """The first training frame of ``synthetic_set``: its id, point, calibration, label and
    image files and the set's root."""
    velodyne = Path(synthetic_set.frame_dir('velodyne'))
    first = sorted(velodyne.iterdir())[0]
    return dict(
        id=first.stem,
        points=str(first),
        calib=str(Path(synthetic_set.frame_dir('calib')) / f'{first.stem}.txt'),
        labels=str(Path(synthetic_set.frame_dir('label_2')) / f'{first.stem}.txt'),
        image=str(Path(synthetic_set.frame_dir('image_2')) / f'{first.stem}.jpg'),
        root=synthetic_set.root,
    )


@pytest.fixture(scope='session')
def inferencer():
    """The inferencer of the demo config with initialised weights."""
    from t2r_plugin.apis import Talk2RadarInferencer

    return Talk2RadarInferencer(CONFIG)


def _write_checkpoint(path: Path, init_bias=None) -> str:
    import torch
    from mmdet3d.registry import MODELS
    from mmengine.registry import init_default_scope
    from mmengine.runner import save_checkpoint

    from t2r_plugin.testing import load_config

    init_default_scope('mmdet3d')
    cfg = load_config(CONFIG).model
    if init_bias is not None:
        cfg.pts_bbox_head.separate_head.init_bias = init_bias
    torch.manual_seed(0)
    model = MODELS.build(cfg)
    model.init_weights()
    meta = dict(dataset_meta=dict(classes=CLASSES))
    save_checkpoint(dict(state_dict=model.state_dict(), meta=meta), str(path))
    return str(path)


@pytest.fixture(scope='session')
def checkpoint(tmp_path_factory) -> str:
    """A checkpoint of the demo T-RadarNet with initialised weights (seed 0) and its classes."""
    return _write_checkpoint(tmp_path_factory.mktemp('ckpt') / 'demo.pth')


@pytest.fixture(scope='session')
def low_score_checkpoint(tmp_path_factory) -> str:
    """The demo T-RadarNet with initialised weights whose heatmap prior is ``sigmoid(-3) =
    0.047``: every score lies below the model's ``score_threshold`` of 0.1."""
    return _write_checkpoint(tmp_path_factory.mktemp('ckpt') / 'low_scores.pth', init_bias=-3.0)
