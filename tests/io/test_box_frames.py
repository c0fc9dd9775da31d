"""Camera <-> point-sensor boxes (t2r_plugin.io.geometry): the yaw turns with the frame.

Checked against mmdet3d's boxes: their corners, moved between the frames with the
calibration, and ``convert_to(..., correct_yaw=True)`` where the frames differ by a turn
about the vertical only.
"""

import math

import numpy as np
import pytest
import torch
from mmdet3d.structures import Box3DMode, CameraInstance3DBoxes, LiDARInstance3DBoxes

from t2r_plugin.io.geometry import (
    camera_box_corners,
    camera_to_sensor_boxes,
    camera_to_sensor_yaw,
    sensor_to_camera_boxes,
    sensor_to_camera_yaw,
    wrap_angle,
)

AXES = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # x fwd, z up -> camera


def rot(axis, deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    if axis == 'x':
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 'y':
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def calibration(turn, tilt=(0.0, 0.0)):
    """sensor -> camera (4, 4): turned ``turn`` degrees about the sensor z, tilted (y, x)."""
    out = np.eye(4)
    out[:3, :3] = AXES @ rot('y', tilt[0]) @ rot('x', tilt[1]) @ rot('z', turn)
    out[:3, 3] = [0.15, -0.46, -0.9]
    return out


def sensor_boxes(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[
        rng.uniform(3, 45, n),
        rng.uniform(-15, 15, n),
        rng.uniform(-2, 0, n),
        rng.uniform(0.5, 5, (n, 3)),
        rng.uniform(-math.pi, math.pi, n),
    ]


@pytest.mark.parametrize('tilt', [(0.0, 0.0), (0.8, 0.3), (-2.0, 1.5)])
@pytest.mark.parametrize('turn', [0.6, 12.0, -170.0])
def test_sensor_camera_sensor_round_trips_exactly(turn, tilt):
    rt = calibration(turn, tilt)
    boxes = sensor_boxes()
    cam = sensor_to_camera_boxes(boxes, rt)
    back = camera_to_sensor_boxes(cam, rt)
    np.testing.assert_allclose(back[:, :6], boxes[:, :6], atol=1e-9)
    assert np.abs(wrap_angle(back[:, 6] - boxes[:, 6])).max() < 1e-5
    again = sensor_to_camera_boxes(back, rt)  # and camera -> sensor -> camera
    assert np.abs(wrap_angle(again[:, 6] - cam[:, 6])).max() < 1e-5
    # the float32 tensors the datasets and models hold round-trip too
    back32 = camera_to_sensor_yaw(sensor_to_camera_yaw(boxes[:, 6].astype(np.float32), rt), rt)
    assert np.abs(wrap_angle(back32 - boxes[:, 6].astype(np.float32))).max() < 1e-5


@pytest.mark.parametrize('turn', [0.6, 12.0, -170.0])
def test_a_turn_about_the_vertical_is_mmdet3ds_correct_yaw_and_its_corners(turn):
    rt = calibration(turn)
    boxes = sensor_boxes()
    cam = sensor_to_camera_boxes(boxes, rt)
    lidar = LiDARInstance3DBoxes(torch.tensor(boxes, dtype=torch.float32))
    ref = lidar.convert_to(Box3DMode.CAM, torch.tensor(rt, dtype=torch.float32), correct_yaw=True)
    ref = ref.tensor.double().numpy()
    np.testing.assert_allclose(cam[:, :6], ref[:, :6], atol=1e-4)
    assert np.abs(wrap_angle(cam[:, 6] - ref[:, 6])).max() < 1e-5
    camera = CameraInstance3DBoxes(torch.tensor(cam, dtype=torch.float32))
    inv = torch.tensor(np.linalg.inv(rt), dtype=torch.float32)
    ref = camera.convert_to(Box3DMode.LIDAR, inv, correct_yaw=True).tensor.double().numpy()
    assert np.abs(wrap_angle(camera_to_sensor_boxes(cam, rt)[:, 6] - ref[:, 6])).max() < 1e-5
    # the same box in both frames: mmdet3d's LiDAR corners moved to the camera are our camera
    # box's corners (up to their order)
    moved = lidar.corners.double().numpy() @ rt[:3, :3].T + rt[:3, 3]
    ours = camera_box_corners(cam[:, :3], cam[:, 3:6], cam[:, 6])
    np.testing.assert_allclose(np.sort(moved, axis=1), np.sort(ours, axis=1), atol=1e-4)
    # mmdet3d's default drops the turn: its yaw is off by exactly that angle
    plain = lidar.convert_to(Box3DMode.CAM, torch.tensor(rt, dtype=torch.float32))
    off = wrap_angle(cam[:, 6] - plain.tensor[:, 6].double().numpy())
    np.testing.assert_allclose(np.abs(off), math.radians(abs(turn)), atol=1e-5)


def test_a_tilted_frame_keeps_the_heading_within_the_tilt():
    """With a tilt a box cannot be upright in both frames: the camera heading is the sensor
    heading's direction in the camera's ground plane, at most the tilt away from it."""
    rt = calibration(12.0, (2.0, 1.5))
    boxes = sensor_boxes()
    cam = sensor_to_camera_boxes(boxes, rt)
    heading = np.c_[np.cos(boxes[:, 6]), np.sin(boxes[:, 6]), np.zeros(len(boxes))] @ rt[:3, :3].T
    along = np.c_[np.cos(cam[:, 6]), np.zeros(len(cam)), -np.sin(cam[:, 6])]
    cosine = (heading * along).sum(1) / np.linalg.norm(heading, axis=1)
    assert np.degrees(np.arccos(np.clip(cosine, -1, 1))).max() < 2.5  # at most the tilt


@pytest.mark.parametrize('bad', [np.eye(4), np.diag([1.0, -1.0, -1.0, 1.0])])
def test_a_calibration_that_is_not_upright_is_refused(bad):
    with pytest.raises(ValueError, match='lidar2cam rotation .* not a camera / point-sensor'):
        camera_to_sensor_boxes(np.zeros((1, 7)), bad)
    with pytest.raises(ValueError, match='lidar2cam rotation'):
        sensor_to_camera_boxes(np.zeros((1, 7)), bad)
