"""``t2r create-data --sensors``: several sensor folders in one set of info files.

Checked against an independent computation: the frame change is rebuilt here from the two
calibration files' text (``R0_rect @ Tr_velo_to_cam`` per folder), and the radar points,
loaded in the LiDAR reference frame, fall in the LiDAR-frame boxes.
"""

import os
import os.path as osp
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mmdet3d.registry import DATASETS
from mmengine.registry import init_default_scope

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.datasets.multi_sensor_converter import create_multi_sensor_info_files
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.safe_load import load_info_file
from tests import REPO
from tests.datasets.box_geometry import calib_matrix, inside, lidar_radar_pipeline

SENSORS = ['radar_5frames', 'lidar']


@pytest.fixture(scope='module')
def converted(release_root, tmp_path_factory):
    out = tmp_path_factory.mktemp('multi_sensor') / 'infos'
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [sys.executable, '-m', 't2r_plugin.cli', 'create-data', '--root', release_root.root]
    cmd += ['--sensors', ','.join(SENSORS), '--out', str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    assert 'boxes in the lidar frame' in run.stdout
    return release_root.root, out


def test_every_sample_names_both_sensors_with_the_frame_change(converted):
    root, out = converted
    for split in ('train', 'val', 'test'):
        data = load_info_file(out / f'talk2radar_infos_{split}.pkl')
        assert data['metainfo']['sensors'] == SENSORS
        assert data['metainfo']['reference_sensor'] == 'lidar'
        assert data['data_list']
        for info in data['data_list']:
            part = 'testing' if split == 'test' else 'training'
            fid = info['frame_id']
            assert info['lidar_points']['lidar_path'] == f'lidar/{part}/velodyne/{fid}.bin'
            radar = info['sensors']['radar_5frames']
            assert radar['lidar_path'] == f'radar_5frames/{part}/velodyne/{fid}.bin'
            assert radar['num_pts_feats'] == 7 and info['sensors']['lidar']['num_pts_feats'] == 4
            want = np.linalg.inv(calib_matrix(osp.join(root, 'lidar', part, 'calib', fid + '.txt')))
            want = want @ calib_matrix(osp.join(root, 'radar_5frames', part, 'calib', fid + '.txt'))
            assert np.allclose(radar['lidar2ref'], want, atol=1e-9)
            assert np.allclose(info['sensors']['lidar']['lidar2ref'], np.eye(4), atol=1e-9)


def test_radar_points_fall_in_the_boxes_of_the_lidar_frame(converted):
    init_default_scope('mmdet3d')
    root, out = converted
    pipeline = lidar_radar_pipeline()
    dataset = DATASETS.build(
        dict(
            type='Talk2RadarDataset',
            data_root=root,
            ann_file=str(out / 'talk2radar_infos_train.pkl'),
            pipeline=pipeline,
        )
    )

    right = wrong = 0
    for i in range(len(dataset)):
        sample = dataset[i]
        boxes = sample['data_samples'].gt_instances_3d.bboxes_3d.tensor.numpy()
        radar = sample['inputs']['points_radar'].numpy()
        right += inside(radar, boxes).any(1).sum()
        raw = radar.copy()
        raw[:, :3] -= [1.3, 0.0, -1.2]  # back in the radar frame: the frame change undone
        wrong += inside(raw, boxes).any(1).sum()
    assert right > 50 and right > 2 * wrong, (right, wrong)


def test_folders_that_disagree_are_errors_naming_both_files(release_root, tmp_path):
    copy = release_root.copy_to(tmp_path / 'release')
    fid = copy.split_ids('train')[0]
    lidar_points = osp.join(copy.root, 'lidar', 'training', 'velodyne', fid + '.bin')
    radar_points = osp.join(copy.root, 'radar_5frames', 'training', 'velodyne', fid + '.bin')
    os.remove(lidar_points)
    with pytest.raises(InvalidInputError) as err:
        create_multi_sensor_info_files(copy.root, SENSORS, str(tmp_path / 'a'), log=lambda m: None)
    assert radar_points in str(err.value) and lidar_points in str(err.value)
    assert not osp.exists(tmp_path / 'a' / 'talk2radar_infos_train.pkl')

    copy = release_root.copy_to(tmp_path / 'release2')
    for manifest in Path(copy.root).rglob('prompts.jsonl'):
        manifest.unlink()  # the release layout: label_2 gives the objects of each folder
    label = osp.join(copy.root, 'lidar', 'training', 'label_2', fid + '.txt')
    lines = open(label).read().splitlines()
    assert lines, 'the frame needs a label to change'
    parts = lines[0].split()
    parts[13] = f'{float(parts[13]) + 2.0:.2f}'  # the first object moved 2 m in z
    with open(label, 'w') as f:
        f.write('\n'.join([' '.join(parts)] + lines[1:]) + '\n')
    with pytest.raises(InvalidInputError, match='instances differ between') as err:
        create_multi_sensor_info_files(copy.root, SENSORS, str(tmp_path / 'b'), log=lambda m: None)
    assert label in str(err.value)
    assert osp.join(copy.root, 'radar_5frames', 'training', 'label_2', fid + '.txt') in str(
        err.value
    )


def test_bad_arguments(release_root, tmp_path):
    with pytest.raises(InvalidInputError, match='two or more distinct'):
        create_multi_sensor_info_files(release_root.root, ['lidar'], str(tmp_path))
    with pytest.raises(InvalidInputError, match="reference sensor 'radar' is not one of"):
        create_multi_sensor_info_files(release_root.root, SENSORS, str(tmp_path), reference='radar')
    env = dict(os.environ, PYTHONPATH=str(REPO))
    base = [sys.executable, '-m', 't2r_plugin.cli', 'create-data', '--root', release_root.root]
    for extra, message in (
        (['--sensor', 'lidar', '--sensors', 'radar_5frames,lidar'], 'not both'),
        (['--sensors', 'radar_5frames,camera'], 'unknown sensor folder(s) camera'),
        (['--reference-sensor', 'lidar'], '--reference-sensor needs --sensors'),
    ):
        run = subprocess.run(
            base + extra + ['--out', str(tmp_path / 'x')], capture_output=True, text=True, env=env
        )
        assert run.returncode != 0 and message in run.stderr, (extra, run.stderr)
    assert not osp.exists(tmp_path / 'x')
