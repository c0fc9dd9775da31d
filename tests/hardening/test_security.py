"""Security: info files execute nothing, ids from them cannot name files outside a folder.

Every reader of info files (the dataset, also when it reads ``data_root`` from the file, the
metric, ``load_info_file``) is given crafted pickles whose payload would create a marker file;
the marker must not exist afterwards and the error must name the file.
"""

import copy
import json
import os
import os.path as osp
import pickle
import subprocess

import numpy as np
import pytest
from mmdet3d.registry import DATASETS
from mmengine.config import Config

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.evaluation.metrics import Talk2RadarMetric
from t2r_plugin.io.file_names import check_file_id
from t2r_plugin.io.safe_load import load_info_file, safe_unpickle
from tests import REPO

from .probe_helpers import metric_samples

DATASET_CONFIG = osp.join(REPO, 'configs', '_base_', 'datasets', 'talk2radar.py')


class _Call:
    """Pickles as ``func(*args)``: what a hostile info file asks the unpickler to run."""

    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


def payloads(marker):
    """Crafted objects whose unpickling would create ``marker``."""
    touch = f'open({str(marker)!r}, "w").close()'
    return {
        'os.system': _Call(os.system, f'touch {marker}'),
        'builtins.exec': _Call(exec, touch),
        'builtins.eval': _Call(eval, touch),
        'subprocess.Popen': _Call(subprocess.Popen, ['touch', str(marker)]),
        'builtins.open': _Call(open, str(marker), 'w'),
        'inside a numpy object array': np.array(
            [_Call(os.system, f'touch {marker}')], dtype=object
        ),
    }


def hostile_info_file(good_ann, path, payload):
    """A real info file with the payload hidden in its first sample (and its metainfo)."""
    data = load_info_file(good_ann)
    data = copy.deepcopy(data)
    data['data_list'][0]['prompt'] = payload
    data['metainfo']['note'] = payload
    with open(path, 'wb') as f:
        pickle.dump(data, f, protocol=2)
    return str(path)


@pytest.mark.parametrize('route', ['load_info_file', 'dataset', 'dataset_data_root', 'metric'])
def test_crafted_info_pickles_execute_nothing(synthetic_set, tmp_path, route, mmdet3d_scope):
    cfg = Config.fromfile(DATASET_CONFIG)
    for name, payload in payloads(tmp_path / 'marker').items():
        ann = hostile_info_file(synthetic_set.infos['val'], tmp_path / 'evil_infos.pkl', payload)
        with pytest.raises(InvalidInputError, match=r'evil_infos\.pkl: refused to load') as err:
            if route == 'load_info_file':
                load_info_file(ann)
            elif route in ('dataset', 'dataset_data_root'):
                ds_cfg = copy.deepcopy(cfg.val_dataloader.dataset)
                ds_cfg.update(ann_file=ann, data_root=synthetic_set.root)
                if route == 'dataset_data_root':
                    ds_cfg.update(data_root=None)
                DATASETS.build(ds_cfg)
            else:
                metric = Talk2RadarMetric(ann_file=ann)
                metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
                metric.process({}, metric_samples([0]))
        assert not (tmp_path / 'marker').exists(), f'{name}: the payload ran'
        assert '\n' not in str(err.value)


def test_info_pickles_of_every_legitimate_kind_still_load(tmp_path):
    obj = dict(
        metainfo=dict(dataset='Talk2Radar', classes=['Car'], version=np.float64(1.0)),
        data_list=[
            dict(
                sample_idx=np.int64(3),
                arr=np.arange(6, dtype=np.float32).reshape(2, 3),
                names=np.array(['Car'], dtype='<U3'),
                nested=[(1, 2.5, None, True, b'b', {'k': {1, 2}}, frozenset([3]))],
            )
        ],
    )
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
        back = safe_unpickle(pickle.dumps(obj, protocol=protocol), f'proto{protocol}.pkl')
        np.testing.assert_array_equal(back['data_list'][0]['arr'], obj['data_list'][0]['arr'])
        assert back['data_list'][0]['nested'] == obj['data_list'][0]['nested']
        assert back['metainfo'] == obj['metainfo']


def test_json_infos_from_create_data_are_read_by_every_reader(
    synthetic_set, tmp_path, mmdet3d_scope
):
    from t2r_plugin.cli import main

    out = tmp_path / 'infos'
    assert (
        main(['create-data', '--root', synthetic_set.root, '--out', str(out), '--format', 'json'])
        == 0
    )
    ann = out / 'talk2radar_infos_val.json'
    assert json.loads(ann.read_text())['metainfo']['dataset'] == 'Talk2Radar'
    pkl = load_info_file(synthetic_set.infos['val'])
    assert load_info_file(ann)['data_list'] == json.loads(json.dumps(pkl['data_list']))
    cfg = Config.fromfile(DATASET_CONFIG)
    ds_cfg = copy.deepcopy(cfg.val_dataloader.dataset)
    ds_cfg.update(ann_file=str(ann), data_root=None)  # data_root read from the JSON file
    assert len(DATASETS.build(ds_cfg)) == len(pkl['data_list'])
    metric = Talk2RadarMetric(ann_file=str(ann))
    metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
    metric.process({}, metric_samples([0, 1]))
    assert len(metric.results) == 2


@pytest.mark.parametrize(
    'bad',
    [
        '../../escaped_0',
        '../x',
        '/etc/passwd',
        'a/b',
        'a\\b',
        '..',
        '.hidden',
        '',
        'a\x00b',
        'x' * 129,
    ],
)
def test_ids_that_would_leave_the_folder_are_refused(bad):
    with pytest.raises(InvalidInputError, match='cannot name a file'):
        check_file_id(bad, 'prompt_id', 'infos.pkl')
    assert check_file_id('00042_1', 'prompt_id', 'infos.pkl') == '00042_1'
    assert check_file_id(17, 'sample_idx', 'infos.pkl') == '17'


def test_metric_refuses_an_escaping_prompt_id(synthetic_set, tmp_path):
    data = copy.deepcopy(load_info_file(synthetic_set.infos['val']))
    data['data_list'][0]['prompt_id'] = '../../escaped_0'
    ann = tmp_path / 'infos' / 'talk2radar_infos_val.pkl'
    ann.parent.mkdir()
    ann.write_bytes(pickle.dumps(data, protocol=2))
    out = tmp_path / 'a' / 'b' / 'pred'
    metric = Talk2RadarMetric(
        ann_file=str(ann), pred_label_dir=str(out), label_file_names='prompt_id'
    )
    metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
    metric.process({}, metric_samples([0, 1]))
    with pytest.raises(InvalidInputError, match=r"prompt_id '\.\./\.\./escaped_0' cannot name"):
        metric.compute_metrics(metric.results)
    assert not (tmp_path / 'a' / 'escaped_0.txt').exists()
    assert not any(out.iterdir())  # nothing at all was written


def test_dataset_refuses_an_escaping_frame_id(synthetic_set, tmp_path, mmdet3d_scope):
    data = copy.deepcopy(load_info_file(synthetic_set.infos['val']))
    data['data_list'][1]['frame_id'] = '../../../tmp/x'
    ann = tmp_path / 'bad_ids.pkl'
    ann.write_bytes(pickle.dumps(data, protocol=2))
    ds_cfg = copy.deepcopy(Config.fromfile(DATASET_CONFIG).val_dataloader.dataset)
    ds_cfg.update(ann_file=str(ann), data_root=synthetic_set.root)
    with pytest.raises(InvalidInputError, match=r"data_list\[1\]: frame_id '.*' cannot name"):
        DATASETS.build(ds_cfg)


def test_no_module_of_the_package_unpickles_outside_the_safe_loaders():
    """Every reader goes through safe_load (infos) or compat.load_weights_file (weights)."""
    package = osp.join(REPO, 't2r_plugin')
    unsafe = []
    for folder, _, files in os.walk(package):
        for name in files:
            path = osp.join(folder, name)
            if not name.endswith('.py') or path.endswith(
                (osp.join('io', 'safe_load.py'), osp.join('t2r_plugin', 'compat.py'))
            ):
                continue
            with open(path, encoding='utf-8') as f:
                for lineno, line in enumerate(f, 1):
                    code = line.split('#', 1)[0]
                    if any(
                        s in code
                        for s in (
                            'mmengine.load(',
                            'from mmengine import load',
                            'fileio import load',
                            'pickle.load(',
                            'pickle.loads(',
                            'Unpickler(',
                        )
                    ) or ('torch.load(' in code and 'weights_only=True' not in code):
                        unsafe.append(f'{osp.relpath(path, REPO)}:{lineno}: {line.strip()}')
    assert not unsafe, unsafe
