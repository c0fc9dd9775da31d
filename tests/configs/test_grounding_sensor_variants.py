"""The sensor rows of benchmarks/grounding.py (issue 21): each variant is the demo T-RadarNet on
the data it says (radar, LiDAR, both), every pipeline gives the model what it reads, and the
dropped-sensor val infos lack exactly that sensor."""

import pytest
import torch
from mmdet3d.registry import DATASETS, MODELS
from mmengine.registry import init_default_scope

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.io.safe_load import load_info_file
from tests.configs._benchmarks import load_benchmark


@pytest.fixture(scope='module')
def bench():
    return load_benchmark('grounding')


@pytest.fixture(scope='module')
def data_root(bench, tmp_path_factory):
    root = str(tmp_path_factory.mktemp('grounding_sensors') / 'data')
    bench.make_synthetic_set(root, 12, seed=3, lidar=True)  # benchmarks/common.py's
    bench.write_dropped_sensor_infos(root)
    return root


TWO_BRANCHES = ('MultiSensorTextConditionedCenterPoint', {'points': 7, 'points_lidar': 4})
#: variant -> (detector class, point keys of a sample and their widths)
EXPECTED = {
    't-radarnet': ('TextConditionedCenterPoint', {'points': 7}),
    'lidar': ('TextConditionedCenterPoint', {'points': 4}),
    'early-fusion': ('TextConditionedCenterPoint', {'points': 10}),
    'concat': TWO_BRANCHES,
    'text-routed': TWO_BRANCHES,
    'text-routed-floor': TWO_BRANCHES,
}


@pytest.mark.parametrize('name', list(EXPECTED))
def test_each_sensor_variant_reads_its_data_and_answers(name, bench, data_root, tmp_path):
    init_default_scope('mmdet3d')
    cfg = bench.variant_config(name, data_root, str(tmp_path), iters=1, seed=0, val_samples=2)
    cls, widths = EXPECTED[name]
    folder = {'t-radarnet': 'radar_5frames', 'lidar': 'lidar'}.get(name, 'lidar-radar5')
    assert cfg.train_dataloader.dataset.ann_file == f'{folder}/talk2radar_infos_train.pkl'
    model = MODELS.build(cfg.model)
    assert type(model).__name__ == cls
    if name in bench.SENSOR_FUSIONS and bench.SENSOR_FUSIONS[name] is not None:
        fusion = bench.SENSOR_FUSIONS[name]
        assert type(model.sensor_fusion).__name__ == fusion['type']
        assert getattr(model.sensor_fusion, 'min_weight', 0.0) == fusion.get('min_weight', 0.0)
    datasets = {}
    for split in ('train_dataloader', 'val_dataloader'):
        ds = dict(cfg[split].dataset, data_root=data_root)
        ds.pop('indices', None)
        datasets[split] = DATASETS.build(ds)
        sample = datasets[split][0]
        got = {k: v.shape[1] for k, v in sample['inputs'].items() if k.startswith('points')}
        assert got == widths, (split, got)
    model.eval()
    batch = model.data_preprocessor(
        dict(
            inputs={k: [v] for k, v in sample['inputs'].items()},
            data_samples=[sample['data_samples']],
        )
    )
    with torch.no_grad():
        (result,) = model(**batch, mode='predict')
    assert result.pred_instances_3d.bboxes_3d.tensor.shape[1] == 7


def test_dropped_sensor_infos_lack_exactly_that_sensor(bench, data_root):
    full = load_info_file(f'{data_root}/lidar-radar5/talk2radar_infos_val.pkl')['data_list']
    for sensor, folder in (('lidar', 'lidar'), ('radar', 'radar_5frames')):
        dropped = load_info_file(f'{data_root}/{bench.dropped_infos(sensor)}')['data_list']
        assert len(dropped) == len(full) > 0
        for a, b in zip(full, dropped, strict=True):
            assert set(a['sensors']) - set(b['sensors']) == {folder}
            assert {k: v for k, v in a.items() if k != 'sensors'} == {
                k: v for k, v in b.items() if k != 'sensors'
            }
