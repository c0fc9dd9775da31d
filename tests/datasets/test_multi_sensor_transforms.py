"""Several sensors through the pipeline: loading into the reference frame, joint augmentation,
early fusion, packing and the multi-sensor data preprocessor.

The samples are the synthetic release's radar_5frames infos (``t2r create-data``) given a
``sensors`` entry with the LiDAR folder's cloud of the same frame; its ``lidar2ref`` is
computed here from the two folders' calibration files (``inv(radar lidar2cam) @ LiDAR
lidar2cam``), so the LiDAR points land in the radar-frame boxes only if the loader applies it.
"""

import copy
import os.path as osp
import pickle

import numpy as np
import pytest
import torch
from mmdet3d.registry import DATASETS, MODELS, TRANSFORMS
from mmengine.dataset import pseudo_collate
from mmengine.registry import init_default_scope

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.datasets.transforms.camera_fov import points_in_camera_fov
from t2r_plugin.datasets.vod_converter import create_info_files
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import calib_to_matrices, read_calib
from tests.datasets.box_geometry import inside

RADAR = ['x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time']
LIDAR = ['x', 'y', 'z', 'reflectance']
SENSORS = dict(
    radar=dict(folder='radar_5frames', use_features=RADAR), lidar=dict(use_features=LIDAR)
)
META = ('sample_idx', 'prompt', 'pcd_horizontal_flip', 'pcd_rotation_angle', 'sensor_point_counts')


@pytest.fixture(autouse=True)
def _scope():
    init_default_scope('mmdet3d')


def lidar2cam(root, sensor, frame_id):
    calib = read_calib(osp.join(root, sensor, 'training', 'calib', frame_id + '.txt'))
    return calib_to_matrices(calib)['lidar2cam']


@pytest.fixture(scope='module')
def multi_sensor_infos(release_root, tmp_path_factory):
    """(data root, info file) of the radar train infos with both sensors' clouds."""
    out = tmp_path_factory.mktemp('multi_sensor_infos')
    written = create_info_files(release_root.root, 'radar_5frames', str(out))
    with open(written['train'], 'rb') as f:
        data = pickle.load(f)
    for info in data['data_list']:
        fid = info['frame_id']
        ref = lidar2cam(release_root.root, 'radar_5frames', fid)
        info['sensors'] = {
            'radar_5frames': dict(info['lidar_points'], lidar2ref=np.eye(4).tolist()),
            'lidar': dict(
                lidar_path=f'lidar/training/velodyne/{fid}.bin',
                num_pts_feats=4,
                lidar2ref=(
                    np.linalg.inv(ref) @ lidar2cam(release_root.root, 'lidar', fid)
                ).tolist(),
            ),
        }
    path = out / 'multi_sensor_infos_train.pkl'
    with open(path, 'wb') as f:
        pickle.dump(data, f)
    return release_root.root, str(path)


def dataset(infos, pipeline):
    root, ann_file = infos
    return DATASETS.build(
        dict(type='Talk2RadarDataset', data_root=root, ann_file=ann_file, pipeline=pipeline)
    )


def pipeline(augment=(), loader=None, pack=True):
    steps = [
        loader or dict(type='LoadMultiSensorPoints', sensors=SENSORS, points_sensor='radar'),
        dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
    ]
    if augment:
        steps.append(dict(type='MultiSensorAugment', transforms=list(augment)))
    if pack:
        keys = ['points', 'points_lidar', 'gt_bboxes_3d', 'gt_labels_3d']
        steps.append(dict(type='PackMultiSensorInputs', keys=keys, meta_keys=META))
    return steps


def membership(sample):
    boxes = sample['data_samples'].gt_instances_3d.bboxes_3d.tensor.numpy()
    clouds = {k: sample['inputs'][k].numpy() for k in ('points', 'points_lidar')}
    return {
        k: (inside(p, boxes), inside(p, boxes, 1e-3), inside(p, boxes, -1e-3))
        for k, p in clouds.items()
    }


def test_loading_puts_every_sensor_in_the_reference_frame_with_its_own_columns(multi_sensor_infos):
    plain = dataset(multi_sensor_infos, pipeline())
    sample = plain[0]
    assert (
        sample['inputs']['points'].shape[1] == 7 and sample['inputs']['points_lidar'].shape[1] == 4
    )
    counts = sample['data_samples'].metainfo['sensor_point_counts']
    assert counts == {
        k: len(sample['inputs'][v]) for k, v in (('radar', 'points'), ('lidar', 'points_lidar'))
    }
    # LiDAR points fall in the radar-frame boxes: many more than without the frame change
    moved = in_boxes = 0
    for i in range(len(plain)):
        s = plain[i]
        boxes = s['data_samples'].gt_instances_3d.bboxes_3d.tensor.numpy()
        lidar = s['inputs']['points_lidar'].numpy()
        in_boxes += inside(lidar, boxes).any(1).sum()
        raw = lidar.copy()
        raw[:, :3] -= np.array([-1.3, 0.0, 1.2])  # the synthetic LiDAR's offset, undone
        moved += inside(raw, boxes).any(1).sum()
    assert in_boxes > 100 and in_boxes > 2 * moved, (in_boxes, moved)


@pytest.mark.parametrize(
    'augment',
    [
        [dict(type='PromptAwareRandomFlip3D', flip_ratio_bev_horizontal=1.0)],
        [
            dict(type='PromptAwareRandomFlip3D', flip_ratio_bev_horizontal=1.0),
            dict(
                type='GlobalRotScaleTrans',
                rot_range=[0.6, 0.6],
                scale_ratio_range=[1.1, 1.1],
                translation_std=[0.5, 0.5, 0.1],
            ),
        ],
        [
            dict(
                type='PromptAwareGlobalRotScaleTrans',
                rot_range=[-0.6, -0.6],
                scale_ratio_range=[0.9, 0.9],
                frozen={'position': ()},  # nothing frozen: the points must move
            )
        ],
    ],
    ids=['flip', 'flip+rotscale', 'prompt-aware-rotscale'],
)
def test_a_flipped_rotated_scene_keeps_every_sensors_points_inside_their_boxes(
    multi_sensor_infos, augment
):
    plain = dataset(multi_sensor_infos, pipeline())
    moved = dataset(multi_sensor_infos, pipeline(augment))
    flipped = 0
    totals = {'points': 0, 'points_lidar': 0}
    for i in range(len(plain)):
        a, b = plain[i], moved[i]
        flipped += bool(b['data_samples'].metainfo.get('pcd_horizontal_flip'))
        for key in totals:
            assert a['inputs'][key].shape == b['inputs'][key].shape
            # the points moved (unless the prompt froze everything) but stay in their boxes
            exact, shrunk, grown = membership(a)[key]
            after = membership(b)[key][0]
            assert (after[shrunk]).all() and not (after & ~grown).any(), (i, key)
            totals[key] += int(exact.sum())
        # every column but x, y, z is untouched, per sensor
        assert torch.equal(a['inputs']['points'][:, 3:], b['inputs']['points'][:, 3:])
        assert torch.equal(a['inputs']['points_lidar'][:, 3:], b['inputs']['points_lidar'][:, 3:])
        assert not torch.allclose(
            a['inputs']['points_lidar'][:, :3], b['inputs']['points_lidar'][:, :3]
        )
    assert totals['points'] > 0 and totals['points_lidar'] > 100
    if augment[0]['type'] == 'PromptAwareRandomFlip3D':
        assert flipped > 0


def test_range_and_camera_filters_act_on_every_sensor(multi_sensor_infos):
    pcr = [0, -10, -3, 30, 10, 2]
    augment = [
        dict(type='CameraFOVFilter'),
        dict(type='PointsRangeFilter', point_cloud_range=pcr),
    ]
    plain = dataset(multi_sensor_infos, [])
    load = TRANSFORMS.build(pipeline()[0])
    filtered = dataset(multi_sensor_infos, pipeline(augment))
    for i in range(3):
        info = plain.get_data_info(i)
        cam = info['images']['CAM2']
        before = load(copy.deepcopy(info))
        after = filtered[i]['inputs']
        for key in ('points', 'points_lidar'):
            xyz = before[key].tensor.numpy()[:, :3]
            keep = points_in_camera_fov(
                xyz, cam['lidar2cam'], cam['cam2img'], (cam['height'], cam['width'])
            )
            keep &= (xyz > pcr[:3]).all(1) & (xyz < pcr[3:]).all(1)  # mmdet3d's in_range_3d
            assert 0 < keep.sum() < len(keep), key
            want = before[key].tensor.numpy()[keep]
            assert np.allclose(after[key].numpy(), want), key


def test_early_fusion_gives_one_flagged_cloud(multi_sensor_infos):
    loader = dict(type='LoadMultiSensorPoints', sensors=SENSORS, early_fusion=True)
    steps = pipeline(loader=loader, pack=False)
    steps.append(
        dict(
            type='Pack3DDetInputs', keys=['points', 'gt_bboxes_3d', 'gt_labels_3d'], meta_keys=META
        )
    )
    fused = dataset(multi_sensor_infos, steps)
    split = dataset(multi_sensor_infos, pipeline())
    points = fused[0]['inputs']['points']
    names = TRANSFORMS.build(loader)(fused.get_data_info(0))['point_feature_names']
    assert names == [
        'x',
        'y',
        'z',
        'radar.RCS',
        'radar.v_r',
        'radar.v_r_compensated',
        'radar.time',
        'lidar.reflectance',
        'is_radar',
        'is_lidar',
    ]
    radar, lidar = split[0]['inputs']['points'], split[0]['inputs']['points_lidar']
    assert points.shape == (len(radar) + len(lidar), 10)
    is_radar = points[:, 8] == 1
    assert torch.equal(points[is_radar][:, :7], radar)
    assert torch.equal(points[~is_radar][:, [0, 1, 2, 7]], lidar)
    assert (points[is_radar][:, [7, 9]] == 0).all() and (points[~is_radar][:, 3:7] == 0).all()
    assert (points[~is_radar][:, 9] == 1).all()


def test_an_absent_sensor_and_the_data_preprocessor(multi_sensor_infos):
    root, ann_file = multi_sensor_infos
    with open(ann_file, 'rb') as f:
        data = pickle.load(f)
    for info in data['data_list'][1::2]:
        del info['sensors']['lidar']
    missing_file = osp.join(osp.dirname(ann_file), 'lidar_missing.pkl')
    with open(missing_file, 'wb') as f:
        pickle.dump(data, f)
    strict = dataset((root, missing_file), pipeline())
    with pytest.raises(InvalidInputError, match="sensor 'lidar' is absent .*allow_missing"):
        strict[1]
    loader = dict(type='LoadMultiSensorPoints', sensors=SENSORS, allow_missing=['lidar'])
    lenient = dataset((root, missing_file), pipeline(loader=loader))
    samples = [lenient[i] for i in range(2)]
    assert samples[1]['inputs']['points_lidar'].shape == (0, 4)
    assert samples[1]['data_samples'].metainfo['sensor_point_counts']['lidar'] == 0
    # the batch goes through the model's data preprocessor: each sensor voxelized on its own
    pcr = [0, -25.6, -3, 51.2, 25.6, 2]
    layer = dict(
        max_num_points=10,
        point_cloud_range=pcr,
        voxel_size=[0.32, 0.32, 5],
        max_voxels=(4000, 4000),
    )
    pre = MODELS.build(
        dict(
            type='MultiSensorDataPreprocessor',
            voxel=True,
            voxel_layer=layer,
            sensor_voxel_layers=dict(lidar=layer),
        )
    )
    batch = pre(pseudo_collate(samples), False)['inputs']
    assert {'points', 'voxels', 'points_lidar', 'voxels_lidar'} <= set(batch)
    assert batch['voxels_lidar']['voxels'].shape[1:] == (10, 4)
    assert batch['voxels']['voxels'].shape[1:] == (10, 7)
    assert set(batch['voxels_lidar']['coors'][:, 0].tolist()) == {0}  # sample 1 has no LiDAR
    assert set(batch['voxels']['coors'][:, 0].tolist()) == {0, 1}


def test_clear_errors(multi_sensor_infos):
    with pytest.raises(ValueError, match='may be missing, so it needs use_features'):
        TRANSFORMS.build(
            dict(type='LoadMultiSensorPoints', sensors=dict(lidar={}), allow_missing=True)
        )
    with pytest.raises(ValueError, match="points_sensor 'camera' is not one of"):
        TRANSFORMS.build(
            dict(type='LoadMultiSensorPoints', sensors=SENSORS, points_sensor='camera')
        )
    load = TRANSFORMS.build(dict(type='LoadMultiSensorPoints', sensors=SENSORS))
    with pytest.raises(InvalidInputError, match='no sensors entry'):
        load(dict(sample_idx=3, lidar_points={}))
    plain = dataset(multi_sensor_infos, [])
    info = plain.get_data_info(0)
    info['sensors']['lidar']['lidar2ref'] = np.eye(3).tolist()
    with pytest.raises(InvalidInputError, match='lidar2ref must be a finite 4 x 4 matrix'):
        load(info)
    pack = TRANSFORMS.build(dict(type='PackMultiSensorInputs', keys=['points', 'points_lidar']))
    with pytest.raises(InvalidInputError, match='no points_lidar to pack'):
        pack(dict(points=torch.zeros(1, 7), sample_idx=0))
