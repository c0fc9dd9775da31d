"""``CameraFOVFilter``: the points the camera sees, with each frame's own calibration."""

import numpy as np
import pytest
import torch
from mmdet3d.structures import LiDARPoints, points_cam2img

from t2r_plugin.datasets.synthetic.scene import vod_like_calibration
from t2r_plugin.datasets.transforms.camera_fov import CameraFOVFilter, points_in_camera_fov
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import calib_to_matrices

HEIGHT, WIDTH = 1216, 1936


def calibration(seed=0):
    mats = calib_to_matrices(vod_like_calibration(np.random.default_rng(seed)))
    return mats['lidar2cam'], mats['cam2img']


def random_points(n=4000, seed=0):
    """Radar-frame points all around the sensor, some behind it, 7 features."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack(
        [rng.uniform(-30, 60, n), rng.uniform(-60, 60, n), rng.uniform(-4, 4, n)]
    ).astype(np.float32)
    return np.column_stack([xyz, rng.normal(size=(n, 4))]).astype(np.float32)


def test_mask_is_what_mmdet3d_projection_puts_inside_the_image():
    lidar2cam, cam2img = calibration()
    pts = random_points()
    mask = points_in_camera_fov(pts[:, :3], lidar2cam, cam2img, (HEIGHT, WIDTH))
    cam = pts[:, :3] @ lidar2cam[:3, :3].T + lidar2cam[:3, 3]
    uvd = points_cam2img(torch.tensor(cam), torch.tensor(cam2img), with_depth=True).numpy()
    want = (
        (uvd[:, 2] >= 0)
        & (uvd[:, 0] >= 0)
        & (uvd[:, 0] < WIDTH)
        & (uvd[:, 1] >= 0)
        & (uvd[:, 1] < HEIGHT)
    )
    assert (mask == want).mean() > 0.999  # float32 vs float64 at the image border
    assert 0.05 < mask.mean() < 0.6  # the camera sees a wedge ahead, not everything
    assert not mask[pts[:, 0] < -2].any()  # nothing behind the camera


def test_transform_drops_the_points_outside_and_counts_them():
    lidar2cam, cam2img = calibration(3)
    pts = random_points(seed=3)
    results = dict(
        points=LiDARPoints(torch.tensor(pts), points_dim=7),
        images=dict(CAM2=dict(lidar2cam=lidar2cam, cam2img=cam2img, height=HEIGHT, width=WIDTH)),
        lidar_path='00003.bin',
    )
    out = CameraFOVFilter()(results)
    mask = points_in_camera_fov(pts[:, :3], lidar2cam, cam2img, (HEIGHT, WIDTH))
    assert torch.equal(out['points'].tensor, torch.tensor(pts[mask]))
    assert out['num_fov_dropped_points'] == int((~mask).sum()) > 0
    assert out['points'].points_dim == 7


def test_must_run_before_augmentation_and_needs_the_calibration():
    lidar2cam, cam2img = calibration()
    images = dict(CAM2=dict(lidar2cam=lidar2cam, cam2img=cam2img, height=HEIGHT, width=WIDTH))
    points = LiDARPoints(torch.tensor(random_points(100)), points_dim=7)
    # RandomFlip3D leaves pcd_horizontal_flip even when it does not flip
    flipped = dict(points=points, images=images, pcd_horizontal_flip=False, lidar_path='a.bin')
    with pytest.raises(InvalidInputError, match='a.bin: CameraFOVFilter must come before'):
        CameraFOVFilter()(flipped)
    with pytest.raises(InvalidInputError, match='needs images.CAM3'):
        CameraFOVFilter(cam='CAM3')(dict(points=points, images=images, lidar_path='a.bin'))
