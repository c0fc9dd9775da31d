"""One key for the data: the top-level ``data_root`` reaches every loader's dataset and, through
the datasets, the evaluators; a loader's own ``data_root`` wins; missing data is named.

The configs are the shipped ones (the demo config on the Talk2Radar dataset base), built by
``RUNNERS.build`` as mmdet3d's ``tools/train.py`` / ``tools/test.py`` build them.
"""

import os.path as osp
import uuid

import pytest
from mmengine.config import Config
from mmengine.registry import DATASETS, RUNNERS

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from t2r_plugin.engine import Talk2RadarRunner, apply_data_root
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.testing import single_thread

INFO = 'radar_5frames/talk2radar_infos_{}.pkl'
LOADERS = ('train_dataloader', 'val_dataloader', 'test_dataloader')


def demo_cfg(work_dir, **options) -> Config:
    cfg = Config.fromfile(str(config_file(DEMO_CONFIG)))
    # several runners in one process must not share logger / visualizer instances
    cfg.merge_from_dict(
        dict(work_dir=str(work_dir), experiment_name=f'dr_{uuid.uuid4().hex[:8]}', **options)
    )
    cfg.visualizer.pop('name', None)
    return cfg


def test_the_dataset_base_derives_nothing_from_data_root(tmp_path):
    cfg = demo_cfg(tmp_path)
    assert cfg.runner_type == 'Talk2RadarRunner' and cfg.data_root == 'data/talk2radar/'
    for key in LOADERS:
        assert 'data_root' not in cfg[key].dataset, key
    for key in ('val_evaluator', 'test_evaluator'):
        assert 'ann_file' not in cfg[key], key


def test_data_root_reaches_every_loader_and_a_loader_setting_wins(tmp_path):
    cfg = demo_cfg(tmp_path, data_root='/data/mine/')
    cfg.val_dataloader.dataset.data_root = '/elsewhere/'
    cfg.test_dataloader.dataset = dict(
        type='RepeatDataset', times=2, dataset=cfg.test_dataloader.dataset
    )
    given = apply_data_root(cfg)
    assert given == ['train_dataloader.dataset', 'test_dataloader.dataset.dataset']
    assert cfg.train_dataloader.dataset.data_root == '/data/mine/'
    assert cfg.val_dataloader.dataset.data_root == '/elsewhere/'
    assert cfg.test_dataloader.dataset.dataset.data_root == '/data/mine/'


def test_runner_with_only_data_root_trains_validates_and_tests_on_it(synthetic_set, tmp_path):
    root = synthetic_set.root
    # exactly what `--cfg-options data_root=DIR` does (DictAction + merge_from_dict)
    cfg = demo_cfg(tmp_path, data_root=root)
    with single_thread():
        runner = RUNNERS.build(cfg)
        assert isinstance(runner, Talk2RadarRunner)
        assert runner.train_dataloader.dataset.ann_file == osp.join(root, INFO.format('train'))
        for split in ('val', 'test'):  # the test loader evaluates val: test has no labels
            loop = getattr(runner, f'{split}_loop')
            want = osp.join(root, INFO.format('val'))
            assert loop.dataloader.dataset.ann_file == want
            (metric,) = loop.evaluator.metrics
            assert metric.ann_file == want  # the metric follows the dataset it evaluates
    # the dumped config keeps the one data key: it follows `--cfg-options data_root=NEW`
    dumped = Config.fromfile(osp.join(runner.work_dir, osp.basename(cfg.filename)))
    assert dumped.data_root == root
    assert all('data_root' not in dumped[key].dataset for key in LOADERS)
    dumped.merge_from_dict(dict(data_root='/new/root/'))
    apply_data_root(dumped)
    assert all(dumped[key].dataset.data_root == '/new/root/' for key in LOADERS)


def test_missing_data_names_the_key_and_the_path_before_the_run(tmp_path):
    cfg = demo_cfg(tmp_path, data_root=str(tmp_path / 'nowhere') + '/')
    runner = RUNNERS.build(cfg)
    want = osp.join(str(tmp_path / 'nowhere') + '/', INFO.format('train'))
    with pytest.raises(InvalidInputError) as err:
        runner.train()
    message = str(err.value)
    assert message.startswith(f'train_dataloader.dataset: info file {want} not found')
    assert '(the top-level data_root)' in message and '--cfg-options data_root=DIR' in message
    with pytest.raises(InvalidInputError, match=r'^test_dataloader\.dataset: info file .*test'):
        runner.test()


def test_a_dataset_without_data_root_builds_lazily_and_says_what_is_missing(
    tmp_path, mmdet3d_scope
):
    cfg = dict(type='Talk2RadarDataset', ann_file=INFO.format('val'), pipeline=[])
    # mmdet3d's init_model builds the test dataset lazily for its metainfo
    meta = DATASETS.build(dict(cfg, lazy_init=True)).metainfo
    assert meta['classes'] == ('Pedestrian', 'Cyclist', 'Car')
    with pytest.raises(InvalidInputError, match='info file not found .no data_root was given'):
        DATASETS.build(cfg)


def test_metric_refuses_an_ann_file_that_is_not_the_evaluated_dataset(synthetic_set):
    from mmdet3d.registry import METRICS

    metric = METRICS.build(dict(type='Talk2RadarMetric', ann_file=synthetic_set.infos['test']))
    metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'], ann_file='/a/val.pkl')
    with pytest.raises(InvalidInputError, match='is not the info file of the dataset'):
        metric.ann_file  # noqa: B018
    unset = METRICS.build(dict(type='Talk2RadarMetric'))
    with pytest.raises(InvalidInputError, match='no ann_file'):
        unset.ann_file  # noqa: B018
    unset.dataset_meta = dict(classes=['Car'], ann_file=synthetic_set.infos['val'])
    assert unset.ann_file == synthetic_set.infos['val']


def test_the_label_less_test_split_is_not_evaluated_but_can_be_written(synthetic_set, tmp_path):
    """Metrics on the test split (no instances) would all be 0: refused, naming the route."""
    from mmdet3d.registry import METRICS

    cfg = Config.fromfile(str(config_file('_base_/datasets/talk2radar.py')))
    assert cfg.test_dataloader.dataset.ann_file == cfg.val_dataloader.dataset.ann_file
    metric = METRICS.build(dict(type='Talk2RadarMetric', ann_file=synthetic_set.infos['test']))
    with pytest.raises(InvalidInputError, match='has no labels.*format_only=True'):
        metric.infos  # noqa: B018
    writer = METRICS.build(
        dict(
            type='Talk2RadarMetric',
            ann_file=synthetic_set.infos['test'],
            format_only=True,
            submission_dir=str(tmp_path / 'sub'),
        )
    )
    assert len(writer.infos) == 18
