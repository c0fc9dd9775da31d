"""Annotations <-> predictions / info instances, with mmdet3d's boxes and P2 projection."""

import numpy as np
import pytest
import torch
from mmdet3d.structures import (
    Box3DMode,
    CameraInstance3DBoxes,
    LiDARInstance3DBoxes,
    points_cam2img,
)

from t2r_plugin.errors import EvaluationWarning, InvalidInputError
from t2r_plugin.evaluation.functional.annotations import (
    annotation_from_instances,
    annotation_from_objects,
    annotation_lines,
    predictions_to_annotation,
    round_trip,
)
from t2r_plugin.io.kitti import parse_label_lines

P2 = np.array([[1495.47, 0, 961.27, 0], [0, 1495.47, 624.90, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
SIZE = (1216, 1936)
CLASSES = ['Pedestrian', 'Cyclist', 'Car']


def lidar2cam(yaw=0.02):
    """Radar-like extrinsics: x forward, y left, z up -> camera, with a small rotation."""
    axes = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = axes @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = [0.05, 0.9, 1.4]
    return out


def test_predictions_follow_mmdet3d_conversion_and_projection():
    boxes = LiDARInstance3DBoxes(
        torch.tensor(
            [[12.0, 1.5, -0.8, 4.2, 1.8, 1.5, 0.4], [25.0, -4.0, -0.9, 0.7, 0.6, 1.7, -2.0]]
        )
    )
    rt = lidar2cam()
    anno = predictions_to_annotation(
        boxes, torch.tensor([0.8, 0.3]), torch.tensor([2, 0]), CLASSES, rt, P2, SIZE
    )
    # the calibration only turns about the vertical: mmdet3d's correct_yaw=True is then exact
    cam = boxes.convert_to(Box3DMode.CAM, torch.tensor(rt, dtype=torch.float32), correct_yaw=True)
    ref = cam.tensor.numpy()
    np.testing.assert_allclose(anno['location'], ref[:, :3], atol=1e-5)
    np.testing.assert_allclose(anno['dimensions'], ref[:, 3:6], atol=1e-5)
    np.testing.assert_allclose(np.cos(anno['rotation_y'] - ref[:, 6]), 1.0, atol=1e-6)
    # and the yaw carries the calibration's 0.02 rad turn (the default convert_to drops it)
    plain = boxes.convert_to(Box3DMode.CAM, torch.tensor(rt, dtype=torch.float32)).tensor
    turn = (anno['rotation_y'] - plain[:, 6].numpy() + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(np.abs(turn), 0.02, atol=1e-5)
    uv = points_cam2img(cam.corners, torch.tensor(P2, dtype=torch.float32)).numpy()
    box2d = np.concatenate([uv.min(1), uv.max(1)], 1)
    np.testing.assert_allclose(anno['bbox'], box2d, atol=1e-2)  # both fully in the image
    np.testing.assert_allclose(
        anno['alpha'], anno['rotation_y'] - np.arctan2(ref[:, 0], ref[:, 2]), atol=1e-6
    )
    assert anno['name'].tolist() == ['Car', 'Pedestrian']
    assert anno['score'].tolist() == pytest.approx([0.8, 0.3])


def test_image_boxes_are_clipped_and_unseen_boxes_dropped():
    boxes = LiDARInstance3DBoxes(
        torch.tensor(
            [
                [8.0, 6.0, -0.8, 4.2, 1.8, 1.5, 0.0],  # partly left of the image
                [0.5, 3.0, -0.8, 4.2, 1.8, 1.5, 0.0],  # reaches behind the camera plane
                [-10.0, 0.0, -0.8, 4.2, 1.8, 1.5, 0.0],  # behind the camera
                [5.0, 40.0, -0.8, 4.2, 1.8, 1.5, 0.0],  # far outside the field of view
            ]
        )
    )
    anno = predictions_to_annotation(
        boxes, torch.ones(4), torch.full((4,), 2), CLASSES, lidar2cam(0.0), P2, SIZE
    )
    assert len(anno['name']) == 2
    assert np.isfinite(anno['bbox']).all()
    # 0-based pixel coordinates: the last column / row is width - 1 / height - 1
    assert (anno['bbox'][:, [0, 2]] >= 0).all() and (anno['bbox'][:, [0, 2]] <= 1935).all()
    assert (anno['bbox'][:, [1, 3]] >= 0).all() and (anno['bbox'][:, [1, 3]] <= 1215).all()
    assert anno['bbox'][0, 0] == 0.0 and anno['bbox'][0, 2] > 0  # clipped at the left
    assert anno['bbox'][1, 0] == 0.0  # straddles: to the edge
    assert (anno['bbox'][:, 3] - anno['bbox'][:, 1] > 40).all()


def test_camera_boxes_pass_through_and_empty_predictions():
    cam = CameraInstance3DBoxes(torch.tensor([[1.0, 1.6, 15.0, 4.0, 1.5, 1.8, 0.3]]))
    anno = predictions_to_annotation(cam, [0.5], [1], CLASSES, lidar2cam(), P2, SIZE)
    np.testing.assert_allclose(anno['location'], [[1.0, 1.6, 15.0]], atol=1e-6)
    assert anno['name'][0] == 'Cyclist'
    empty = predictions_to_annotation(
        LiDARInstance3DBoxes(torch.zeros(0, 7)), [], [], CLASSES, lidar2cam(), P2, SIZE
    )
    assert len(empty['name']) == 0 and empty['bbox'].shape == (0, 4)


def test_bad_predictions_are_rejected():
    boxes = LiDARInstance3DBoxes(torch.tensor([[12.0, 1.5, -0.8, 4.2, 1.8, 1.5, 0.4]]))
    with pytest.raises(InvalidInputError, match='out of range'):
        predictions_to_annotation(boxes, [0.5], [3], CLASSES, lidar2cam(), P2, SIZE, 's1')
    with pytest.raises(InvalidInputError, match='s1: predicted boxes or scores contain NaN'):
        predictions_to_annotation(boxes, [float('nan')], [0], CLASSES, lidar2cam(), P2, SIZE, 's1')
    with pytest.raises(InvalidInputError, match='must be mmdet3d 3D boxes'):
        predictions_to_annotation(boxes.tensor, [0.5], [0], CLASSES, lidar2cam(), P2, SIZE)
    with pytest.raises(InvalidInputError, match='1 boxes but 2 scores'):
        predictions_to_annotation(boxes, [0.5, 0.2], [0], CLASSES, lidar2cam(), P2, SIZE)


def test_label_lines_round_trip():
    boxes = LiDARInstance3DBoxes(torch.tensor([[12.0, 1.5, -0.8, 4.2, 1.8, 1.5, 0.4]]))
    anno = predictions_to_annotation(boxes, [0.123456789], [2], CLASSES, lidar2cam(), P2, SIZE)
    lines = annotation_lines(anno)
    assert len(lines[0].split()) == 16 and lines[0].startswith('Car 0.00 0 ')
    back = annotation_from_objects(parse_label_lines(lines, prediction=True))
    for key in ('bbox', 'dimensions', 'location', 'rotation_y', 'alpha'):
        np.testing.assert_allclose(back[key], anno[key], atol=5e-5)
    assert back['score'][0] == 0.1235  # SCORE_DECIMALS
    assert round_trip(back)['location'].tolist() == back['location'].tolist()


def test_ground_truth_from_info_instances():
    inst = [
        dict(
            name='Van',
            bbox=[1, 2, 3, 4],
            bbox_3d=[1, 2, 3, 4.5, 2.0, 1.9, 0.1],
            truncated=0.0,
            occluded=1,
            alpha=-0.2,
            bbox_label=-1,
            bbox_label_3d=-1,
        ),
        dict(
            name='DontCare',
            bbox=[5, 6, 7, 8],
            bbox_3d=[-1000, -1000, -1000, -1, -1, -1, -10],
            truncated=-1,
            occluded=-1,
            alpha=-10,
        ),
    ]
    anno = annotation_from_instances(inst, 'infos.pkl (sample_idx 0)')
    assert anno['name'].tolist() == ['Van', 'DontCare']
    assert anno['dimensions'][0].tolist() == [4.5, 2.0, 1.9]
    assert annotation_lines(anno, with_score=False)[0] == (
        'Van 0.00 1 -0.2000 1.0000 2.0000 3.0000 4.0000 2.0000 1.9000 4.5000 1.0000 2.0000 '
        '3.0000 0.1000'
    )
    with pytest.raises(InvalidInputError, match=r'infos.pkl \(sample_idx 0\): instance 0'):
        annotation_from_instances([dict(name='Car', bbox=[1, 2, 3, 4])], 'infos.pkl (sample_idx 0)')
    with pytest.raises(InvalidInputError, match='NaN'):
        annotation_from_instances([dict(inst[0], alpha=float('nan'))], 'x')
    # the label rules of t2r_plugin.io.kitti hold for instances too
    with pytest.raises(InvalidInputError, match=r'x: instance 0 \(Van\): occlusion level'):
        annotation_from_instances([dict(inst[0], occluded=1.7)], 'x')
    with pytest.raises(InvalidInputError, match=r'x: instance 0 \(Van\): box size'):
        annotation_from_instances([dict(inst[0], bbox_3d=[1, 2, 3, 0.0, 2.0, 1.9, 0.1])], 'x')


def test_degenerate_predicted_boxes_are_dropped_with_a_count():
    boxes = LiDARInstance3DBoxes(
        torch.tensor(
            [[12.0, 1.5, -0.8, 4.2, 1.8, 1.5, 0.4], [14.0, 1.5, -0.8, 4.2, 1e-6, 1.5, 0.4]]
        )
    )
    with pytest.warns(EvaluationWarning, match='s1: dropped 1 of 2 predicted boxes'):
        anno = predictions_to_annotation(
            boxes, [0.5, 0.6], [2, 2], CLASSES, lidar2cam(), P2, SIZE, 's1'
        )
    assert anno['score'].tolist() == [0.5]
    assert round_trip(anno)['name'].tolist() == ['Car']
