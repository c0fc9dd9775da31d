"""Talk2CarDataset with mmdet3d's nuScenes transforms: the command, its referent, the sweeps."""

import pickle

import numpy as np
import pytest
from mmdet3d.registry import DATASETS

import t2r_plugin.registration  # noqa: F401

META_KEYS = ('sample_idx', 'prompt', 'prompt_id', 'token', 'lidar2cam', 'box_type_3d')
LOAD = [
    dict(type='LoadPointsFromFile', coord_type='LIDAR', load_dim=5, use_dim=5),
    dict(type='LoadPointsFromMultiSweeps', sweeps_num=9, use_dim=[0, 1, 2, 3, 4]),
]
TRAIN = LOAD + [
    dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
    dict(
        type='Pack3DDetInputs', keys=['points', 'gt_bboxes_3d', 'gt_labels_3d'], meta_keys=META_KEYS
    ),
]
TEST = LOAD + [dict(type='Pack3DDetInputs', keys=['points'], meta_keys=META_KEYS)]


pytestmark = pytest.mark.usefixtures('mmdet3d_scope')


def build(ann_file, pipeline=TRAIN, **kwargs):
    return DATASETS.build(
        dict(type='Talk2CarDataset', ann_file=ann_file, pipeline=pipeline, **kwargs)
    )


def test_each_command_is_a_sample_with_its_referent(talk2car_infos):
    dataset = build(talk2car_infos['train'], with_velocity=False, filter_empty_gt=False)
    raw = pickle.load(open(talk2car_infos['train'], 'rb'))['data_list']
    assert len(dataset) == len(raw)
    assert dataset.metainfo['ann_file'] == talk2car_infos['train']  # what Talk2CarMetric evaluates
    for i, info in enumerate(raw):
        sample = dataset[i]['data_samples']
        assert sample.metainfo['prompt'] == info['prompt']
        assert sample.metainfo['prompt_id'] == info['prompt_id']
        gt = sample.gt_instances_3d
        inst = info['instances'][0]
        if inst['name'] not in dataset.metainfo['classes'] or inst['num_lidar_pts'] == 0:
            assert len(gt.labels_3d) == 0  # not a detection class: no training target
            continue
        assert gt.labels_3d.tolist() == [dataset.metainfo['classes'].index(inst['name'])]
        box = gt.bboxes_3d
        np.testing.assert_allclose(box.gravity_center[0].numpy(), inst['bbox_3d'][:3], atol=1e-4)
        np.testing.assert_allclose(box.tensor[0, 3:7].numpy(), inst['bbox_3d'][3:7], atol=1e-4)


def test_points_hold_the_key_frame_and_its_sweeps(talk2car_infos):
    dataset = build(talk2car_infos['val'], pipeline=TEST, test_mode=True)
    info = pickle.load(open(talk2car_infos['val'], 'rb'))['data_list'][-1]
    points = dataset[len(dataset) - 1]['inputs']['points']
    root = dataset.data_root
    key = np.fromfile(f'{root}/samples/LIDAR_TOP/{info["lidar_points"]["lidar_path"]}', np.float32)
    sweeps = [
        np.fromfile(f'{root}/{s["lidar_points"]["lidar_path"]}', np.float32)
        for s in info['lidar_sweeps'][:9]
    ]
    assert points.shape == (sum(len(a) for a in [key, *sweeps]) // 5, 5)
    lags = np.unique(points[:, 4].numpy().round(3))
    assert lags[0] == 0.0 and len(lags) == 1 + min(9, len(info['lidar_sweeps']))


def test_velocity_and_class_lists(talk2car_infos):
    with_velocity = build(talk2car_infos['train'])
    assert with_velocity[0]['data_samples'].gt_instances_3d.bboxes_3d.tensor.shape[1] == 9
    # one class of the split's referents: every kept command has it as label 0
    first = int(with_velocity[0]['data_samples'].gt_instances_3d.labels_3d[0])
    name = with_velocity.metainfo['classes'][first]
    only_one = build(talk2car_infos['train'], metainfo=dict(classes=[name]), with_velocity=False)
    assert 0 < len(only_one) < len(with_velocity)
    for i in range(len(only_one)):
        assert only_one[i]['data_samples'].gt_instances_3d.labels_3d.tolist() == [0]
    with pytest.raises(ValueError, match=r"configured classes \['tram'\]"):
        build(talk2car_infos['train'], metainfo=dict(classes=['tram']))


def test_test_split_and_foreign_files(talk2car_infos, synthetic_set):
    test = build(talk2car_infos['test'], pipeline=TEST, test_mode=True)
    assert len(test) == 6 and all(len(test.get_data_info(i)['instances']) == 0 for i in range(6))
    with pytest.raises(ValueError, match='metainfo.dataset is .*Talk2Radar.*expected "Talk2Car"'):
        build(synthetic_set.infos['val'], test_mode=True)
    with pytest.raises(ValueError, match='info file not found'):
        build(talk2car_infos['val'] + '.missing', test_mode=True)
