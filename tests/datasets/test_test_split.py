"""The release's test split (testing/: prompts, no labels) through the dataset, the inferencer
and a lidar folder of the release; training on it is a clear error."""

import copy
import math
import os.path as osp

import mmengine
import numpy as np
import pytest
from mmdet3d.registry import DATASETS
from mmengine.config import Config
from mmengine.registry import init_default_scope

import t2r_plugin  # noqa: F401
from t2r_plugin.datasets.synthetic import synthesize_frame
from t2r_plugin.datasets.vod_converter import create_info_files
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import calib_to_matrices, read_calib, read_label_file
from tests import REPO

CONFIG = osp.join(REPO, 'configs', '_base_', 'datasets', 'talk2radar.py')


@pytest.fixture(scope='module')
def cfg():
    init_default_scope('mmdet3d')
    return Config.fromfile(CONFIG)


def _build(cfg, key, root, ann_file):
    ds_cfg = copy.deepcopy(cfg[key].dataset)
    ds_cfg.update(data_root=root, ann_file=ann_file)
    return DATASETS.build(ds_cfg)


def test_test_split_infos_go_through_the_test_pipeline(cfg, synthetic_set):
    test = mmengine.load(synthetic_set.infos['test'])
    assert test['metainfo']['has_labels'] is False
    ds = _build(cfg, 'test_dataloader', synthetic_set.root, synthetic_set.infos['test'])
    assert len(ds) == len(test['data_list']) == 3 * len(synthetic_set.split_ids('test'))
    for i in range(len(ds)):
        item = ds[i]
        meta = item['data_samples'].metainfo
        assert meta['prompt'] == test['data_list'][i]['prompt']
        assert item['inputs']['points'].shape[1] == 7
        assert len(item['data_samples'].eval_ann_info['gt_bboxes_3d']) == 0  # no labels


def test_training_on_the_label_less_split_is_refused(cfg, synthetic_set):
    with pytest.raises(InvalidInputError, match="the 'test' split has no labels"):
        _build(cfg, 'train_dataloader', synthetic_set.root, synthetic_set.infos['test'])


def test_inferencer_answers_prompts_on_a_test_frame(synthetic_set):
    from t2r_plugin.apis import Talk2RadarInferencer
    from t2r_plugin.config_files import DEMO_CONFIG, config_file

    info = mmengine.load(synthetic_set.infos['test'])['data_list'][0]
    points = osp.join(synthetic_set.root, info['lidar_points']['lidar_path'])
    calib = osp.join(synthetic_set.frame_dir('calib', 'testing'), info['frame_id'] + '.txt')
    assert '/testing/' in points
    inferencer = Talk2RadarInferencer(str(config_file(DEMO_CONFIG)))  # initialised weights
    results = inferencer(points, [info['prompt'], 'the car ahead'], calib=calib, score_thr=0.0)
    assert [r['prompt'] for r in results][1] == 'the car ahead'
    for res in results:
        assert len(res['bboxes_3d']) == len(res['scores_3d']) and 'kitti_lines' in res


def _sensor_boxes(label_file, calib_file):
    """Label boxes (camera frame) moved to the point sensor's frame with the folder's own
    calibration: (centre bottom (3,), l, w, h, yaw) each."""
    lidar2cam = calib_to_matrices(read_calib(calib_file))['lidar2cam']
    cam2lidar = np.linalg.inv(lidar2cam)
    boxes = []
    for obj in read_label_file(label_file):
        h, w, length = obj.dimensions
        bottom = cam2lidar @ np.r_[obj.location, 1.0]
        ry = obj.rotation_y
        direction = cam2lidar[:3, :3] @ np.array([math.cos(ry), 0.0, -math.sin(ry)])
        boxes.append((bottom[:3], length, w, h, math.atan2(direction[1], direction[0])))
    return boxes


def _inside(points, box, pad=0.15):
    centre, length, w, h, yaw = box
    d = points[:, :3] - centre
    c, s = math.cos(yaw), math.sin(yaw)
    lx, ly = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    return (
        (np.abs(lx) <= length / 2 + pad)
        & (np.abs(ly) <= w / 2 + pad)
        & (d[:, 2] >= -pad)
        & (d[:, 2] <= h + pad)
    )


@pytest.mark.parametrize('sensor', ['lidar', 'radar'])
def test_each_sensor_folder_holds_the_same_scenes(release_root, sensor):
    """Labels and prompts are the folders' common ground truth; each folder's own calibration
    puts its points inside the labelled boxes (LiDAR: a separate roof-mounted frame)."""
    for fid in release_root.split_ids('train')[:4]:
        frame = synthesize_frame(int(fid), seed=release_root.seed, sensor=sensor)
        label = osp.join(release_root.frame_dir('label_2', sensor=sensor), fid + '.txt')
        other = osp.join(release_root.frame_dir('label_2', sensor='radar_5frames'), fid + '.txt')
        assert open(label).read() == open(other).read()  # the same labels in every folder
        points = np.fromfile(
            osp.join(release_root.frame_dir('velodyne', sensor=sensor), fid + '.bin'),
            dtype=np.float32,
        ).reshape(-1, 4 if sensor == 'lidar' else 7)
        np.testing.assert_array_equal(points, frame.points)
        calib = osp.join(release_root.frame_dir('calib', sensor=sensor), fid + '.txt')
        prompt = frame.prompts[0]
        boxes = _sensor_boxes(label, calib)
        assert len(boxes) == len(prompt.referents)
        for box, index in zip(boxes, prompt.referents, strict=True):
            own = frame.point_owner == index
            if sensor == 'radar':  # moving objects' earlier scans trail behind; scan 0 only
                own &= points[:, 6] == 0
            if own.sum():
                assert _inside(points[own], box).mean() >= 0.95, (fid, index)


def test_lidar_folder_trains_through_the_dataset(cfg, release_root, tmp_path):
    written = create_info_files(release_root.root, 'lidar', str(tmp_path))
    ds_cfg = copy.deepcopy(cfg.train_dataloader.dataset)
    ds_cfg.update(
        data_root=release_root.root,
        ann_file=written['train'],
        pipeline=[
            dict(type='LoadTalk2RadarPoints', use_features=['x', 'y', 'z', 'reflectance']),
            dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
            dict(type='Pack3DDetInputs', keys=['points', 'gt_bboxes_3d', 'gt_labels_3d']),
        ],
    )
    ds = DATASETS.build(ds_cfg)
    item = ds[0]
    assert item['inputs']['points'].shape[1] == 4
    assert len(item['data_samples'].gt_instances_3d.bboxes_3d) >= 1
