"""A release whose LiDAR is turned against the radar: the frame change is a real rotation.

The synthetic release's LiDAR frame is its radar frame moved to the roof (a translation only).
Here the LiDAR folder of a copy is re-expressed in a frame turned by 12 degrees about its z
axis and moved: every LiDAR point and that folder's ``Tr_velo_to_cam`` are rewritten so that
the scene, the labels (camera frame) and the radar folder stay as they were. ``create-data
--sensors radar_5frames,lidar`` must then give the radar points a rotating ``lidar2ref``, and
the converted radar points must fall in the same boxes, in the LiDAR frame, as the raw radar
points do in the camera frame, which is computed here without the converter, the loader or
mmdet3d's boxes (camera box corners and a convex-hull test). The datasets' boxes must turn with
the frame (their yaw too), and boxes put into the turned frame here score 100 in the metric.
"""

import math
import os
import os.path as osp
import shutil

import mmengine
import numpy as np
import pytest
import torch
from mmdet3d.registry import DATASETS, METRICS
from mmdet3d.structures import Det3DDataSample, LiDARInstance3DBoxes
from mmengine.evaluator import Evaluator
from mmengine.registry import init_default_scope
from mmengine.structures import InstanceData
from scipy.spatial import Delaunay

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.datasets.multi_sensor_converter import create_multi_sensor_info_files
from t2r_plugin.datasets.synthetic.scene import LIDAR_ORIGIN
from t2r_plugin.io.geometry import camera_box_corners
from t2r_plugin.io.kitti import read_calib, write_calib
from t2r_plugin.io.safe_load import load_info_file
from tests.datasets.box_geometry import calib_matrix, inside, lidar_radar_pipeline

YAW = math.radians(12.0)
#: The new LiDAR frame: a point p of the synthetic LiDAR frame is R p + t in it.
R = np.array([[math.cos(YAW), -math.sin(YAW), 0.0], [math.sin(YAW), math.cos(YAW), 0.0],
              [0.0, 0.0, 1.0]])  # fmt: skip
T = np.array([0.4, -0.7, 0.25])
RADAR_FEATURES = ['x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time']
CLASSES = ['Pedestrian', 'Cyclist', 'Car']


def rigid(rotation, translation):
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rotation, translation
    return m


@pytest.fixture(scope='module')
def turned(release_root, tmp_path_factory):
    """A copy of the release (radar_5frames and lidar) with the LiDAR frame turned, converted."""
    root = tmp_path_factory.mktemp('turned') / 'talk2radar'
    os.makedirs(root)
    for name in os.listdir(release_root.root):
        src = osp.join(release_root.root, name)
        if osp.isfile(src):
            shutil.copy(src, root / name)
        elif name in ('ImageSets', 'radar_5frames', 'lidar'):
            shutil.copytree(src, root / name)
    new_from_old = rigid(R, T)
    for part in ('training', 'testing'):
        velodyne = root / 'lidar' / part / 'velodyne'
        for name in sorted(os.listdir(velodyne)):
            points = np.fromfile(velodyne / name, dtype=np.float32).reshape(-1, 4)
            points[:, :3] = points[:, :3] @ R.T.astype(np.float32) + T.astype(np.float32)
            points.tofile(velodyne / name)
            calib_file = root / 'lidar' / part / 'calib' / (name[:-4] + '.txt')
            calib = read_calib(calib_file)
            tr = rigid(calib['Tr_velo_to_cam'][:, :3], calib['Tr_velo_to_cam'][:, 3])
            tr = tr @ np.linalg.inv(new_from_old)  # the same camera point for the moved one
            write_calib(calib_file, calib['P2'], calib['R0_rect'], tr[:3])
    out = root / 'lidar-radar5'
    create_multi_sensor_info_files(
        str(root), ['radar_5frames', 'lidar'], str(out), log=lambda m: None
    )
    return root, out


def test_the_radar_frame_change_is_the_rotation_built_here(turned):
    _, out = turned
    # radar -> synthetic LiDAR frame: p - LIDAR_ORIGIN; then into the turned frame
    want = rigid(R, T) @ rigid(np.eye(3), -np.asarray(LIDAR_ORIGIN))
    for split in ('train', 'val', 'test'):
        data = load_info_file(out / f'talk2radar_infos_{split}.pkl')
        for info in data['data_list']:
            got = np.asarray(info['sensors']['radar_5frames']['lidar2ref'])
            assert np.allclose(got, want, atol=1e-5)
    angle = math.degrees(math.acos((np.trace(got[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(12.0, abs=1e-3)


def lidar_frame_boxes(instances, lidar2cam):
    """The instances' camera boxes in the sensor frame of ``lidar2cam``, computed here.

    The bottom centre goes through ``inv(lidar2cam)``; the heading is the camera-frame heading
    vector ``(cos ry, 0, -sin ry)`` turned into the sensor frame (its yaw follows the frame's
    rotation); sizes l, w, h.
    """
    cam2lidar = np.linalg.inv(lidar2cam)
    boxes = []
    for inst in instances:
        x, y, z, length, h, w, ry = inst['bbox_3d']
        centre = cam2lidar[:3, :3] @ [x, y, z] + cam2lidar[:3, 3]
        heading = cam2lidar[:3, :3] @ [math.cos(ry), 0.0, -math.sin(ry)]
        boxes.append([*centre, length, w, h, math.atan2(heading[1], heading[0])])
    return np.array(boxes).reshape(-1, 7)


def camera_counts(root, fid, instances):
    """Radar points per camera box: the raw file in its own calibration's camera frame."""
    raw = np.fromfile(root / 'radar_5frames/training/velodyne' / f'{fid}.bin', np.float32)
    raw = raw.reshape(-1, 7)[:, :3].astype(np.float64)
    radar2cam = calib_matrix(root / 'radar_5frames/training/calib' / f'{fid}.txt')
    cam = raw @ radar2cam[:3, :3].T + radar2cam[:3, 3]
    counts = []
    for inst in instances:
        x, y, z, length, h, w, ry = inst['bbox_3d']
        corners = camera_box_corners([[x, y, z]], [[length, h, w]], [ry])[0]
        counts.append(int((Delaunay(corners).find_simplex(cam) >= 0).sum()))
    return counts, raw


@pytest.fixture(scope='module')
def turned_dataset(turned):
    init_default_scope('mmdet3d')
    root, out = turned
    pipeline = lidar_radar_pipeline()
    return DATASETS.build(
        dict(
            type='Talk2RadarDataset',
            data_root=str(root),
            ann_file=str(out / 'talk2radar_infos_train.pkl'),
            pipeline=pipeline,
        )
    )


def test_converted_radar_points_fall_in_the_same_boxes_as_in_the_camera_frame(
    turned, turned_dataset
):
    root, _ = turned
    ours, theirs, unmoved = [], [], []
    for i in range(len(turned_dataset)):
        info = turned_dataset.get_data_info(i)
        radar = turned_dataset[i]['inputs']['points_radar'].numpy()
        lidar2cam = calib_matrix(root / 'lidar/training/calib' / f'{info["frame_id"]}.txt')
        boxes = lidar_frame_boxes(info['instances'], lidar2cam)
        ours += inside(radar, boxes).sum(0).tolist()
        counts, raw = camera_counts(root, info['frame_id'], info['instances'])
        theirs += counts
        unmoved += inside(raw, boxes).sum(0).tolist()  # the radar frame taken as the LiDAR's
    ours, theirs = np.array(ours), np.array(theirs)
    assert len(ours) == len(theirs) and theirs.sum() > 100
    assert np.abs(ours - theirs).max() <= 1, (ours, theirs)  # a point on a face at most
    assert np.abs(ours - theirs).sum() <= 0.02 * theirs.sum()
    assert sum(unmoved) < 0.5 * theirs.sum()


def test_the_datasets_boxes_turn_with_the_frame(turned, turned_dataset):
    root, _ = turned
    for i in range(len(turned_dataset)):
        info = turned_dataset.get_data_info(i)
        boxes = turned_dataset[i]['data_samples'].gt_instances_3d.bboxes_3d.tensor.numpy()
        lidar2cam = calib_matrix(root / 'lidar/training/calib' / f'{info["frame_id"]}.txt')
        want = lidar_frame_boxes(info['instances'], lidar2cam)
        assert np.allclose(boxes[:, :6], want[:, :6], atol=1e-3)
        turn = (boxes[:, 6] - want[:, 6] + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(turn).max() < math.radians(0.1), np.degrees(turn)


def test_perfect_predictions_in_the_turned_frame_score_100(turned, tmp_path):
    """Boxes put in the LiDAR frame by the heading computed here score 100 everywhere.

    The predictions are the labels' boxes turned into the LiDAR frame by
    :func:`lidar_frame_boxes` (not by the plugin's conversion); the metric converts them back to
    the camera with the sample's calibration. A yaw that ignored the frame's 12 degree turn
    would leave every written ``rotation_y`` off by that angle and AOS below 99. The devkit
    samples precision at one recall level per true positive (41 levels), so a class scores 100
    only from 41 objects on: the train and val samples are evaluated four times over (as
    distinct samples), which changes nothing else.
    """
    init_default_scope('mmdet3d')
    root, out = turned
    data = load_info_file(out / 'talk2radar_infos_train.pkl')
    originals = data['data_list'] + load_info_file(out / 'talk2radar_infos_val.pkl')['data_list']
    data['data_list'] = [
        dict(info, sample_idx=k * len(originals) + i)
        for k in range(4)
        for i, info in enumerate(originals)
    ]
    ann = tmp_path / 'infos.pkl'
    mmengine.dump(data, ann)
    pred_dir = tmp_path / 'pred'
    metric = dict(
        type='Talk2RadarMetric',
        ann_file=str(ann),
        pred_label_dir=str(pred_dir),
        label_file_names='sample_idx',
        breakdowns=(),
    )
    evaluator = Evaluator(METRICS.build(metric))
    evaluator.dataset_meta = dict(classes=CLASSES)
    samples, want_ry = [], {}
    for info in data['data_list']:
        kept = [inst for inst in info['instances'] if inst['name'] in CLASSES]
        lidar2cam = calib_matrix(root / 'lidar/training/calib' / f'{info["frame_id"]}.txt')
        boxes = lidar_frame_boxes(kept, lidar2cam)
        sample = Det3DDataSample(metainfo=dict(sample_idx=info['sample_idx']))
        sample.pred_instances_3d = InstanceData(
            bboxes_3d=LiDARInstance3DBoxes(torch.tensor(boxes, dtype=torch.float32)),
            labels_3d=torch.tensor([CLASSES.index(inst['name']) for inst in kept]),
            scores_3d=torch.linspace(0.9, 0.5, len(kept)),
        )
        samples.append(sample)
        want_ry[info['sample_idx']] = [inst['bbox_3d'][6] for inst in kept]
    evaluator.process(data_samples=samples)
    res = evaluator.evaluate(len(samples))
    for cls in CLASSES:
        assert res[f'Talk2Radar/EAA/{cls}_num_gt'] >= 41, cls
        for fig in ('3d_R11', 'bev_R11', 'aos_R11', '3d_R40', 'bev_R40', 'aos_R40'):
            got = res[f'Talk2Radar/EAA/{cls}_{fig}']
            assert got == pytest.approx(100.0, abs=1e-3), (cls, fig, got)
    # the written camera labels carry the labels' rotation_y (to the label files' 4 decimals)
    turn = []
    for idx, want in want_ry.items():
        lines = open(pred_dir / f'{idx}.txt').read().split('\n')
        got = [float(line.split()[14]) for line in lines if line.strip()]
        turn += [
            (g - w + math.pi) % (2 * math.pi) - math.pi for g, w in zip(got, want, strict=True)
        ]
    assert len(turn) > 100 and np.abs(turn).max() < 1e-3, np.degrees(np.abs(turn).max())
