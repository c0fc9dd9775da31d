"""Keeping the points that the camera sees, as the View-of-Delft baselines do.

VoD annotates objects only inside the camera image, and its radar and LiDAR baselines
(OpenPCDet's ``FOV_POINTS_ONLY``) drop every point outside it before augmentation: a point is
kept when it lies in front of the camera (rectified depth >= 0) and projects inside the image,
``0 <= u < width`` and ``0 <= v < height``. :func:`points_in_camera_fov` is that rule (numpy),
:class:`CameraFOVFilter` the pipeline transform.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np
from mmcv.transforms import BaseTransform
from mmdet3d.registry import TRANSFORMS

from t2r_plugin.errors import InvalidInputError

#: Keys that mmdet3d's geometric augmentations leave in the results (even when they change
#: nothing): the calibration no longer describes the points once any of them is present.
_AUGMENTATION_KEYS = (
    'transformation_3d_flow',
    'pcd_horizontal_flip',
    'pcd_vertical_flip',
    'pcd_scale_factor',
    'pcd_rotation',
    'pcd_trans',
)


def points_in_camera_fov(
    xyz: np.ndarray, lidar2cam: np.ndarray, cam2img: np.ndarray, image_shape: Tuple[int, int]
) -> np.ndarray:
    """Mask of the points in front of the camera that project inside its image.

    Args:
        xyz: (N, 3) point coordinates in the point-sensor frame (m).
        lidar2cam: (4, 4) point sensor to rectified camera (``R0_rect @ Tr_velo_to_cam``).
        cam2img: (3, 4) or (4, 4) camera projection ``P2``.
        image_shape: Image (height, width) in pixels.

    Returns:
        (N,) bool mask.
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    lidar2cam = np.asarray(lidar2cam, dtype=np.float64)
    cam2img = np.asarray(cam2img, dtype=np.float64)[:3, :4]
    height, width = image_shape
    cam = xyz @ lidar2cam[:3, :3].T + lidar2cam[:3, 3]
    uvw = cam @ cam2img[:, :3].T + cam2img[:, 3]
    # OpenPCDet's depth: the projection's third row minus P2's depth offset, i.e. camera z
    depth = uvw[:, 2] - cam2img[2, 3]
    with np.errstate(divide='ignore', invalid='ignore'):
        u = uvw[:, 0] / uvw[:, 2]
        v = uvw[:, 1] / uvw[:, 2]
    return (depth >= 0) & (u >= 0) & (u < width) & (v >= 0) & (v < height)


@TRANSFORMS.register_module()
class CameraFOVFilter(BaseTransform):
    """Drop the points outside the camera's field of view (VoD's ``FOV_POINTS_ONLY``).

    Uses the sample's own calibration and image size (``images[cam]``: ``lidar2cam``,
    ``cam2img``, ``height``, ``width``, as VoD and Talk2Radar infos hold them), so it must run
    on the points as loaded: before any flip, rotation, scaling or translation (an error
    otherwise, whatever the augmentation drew). Ground-truth boxes are left alone: VoD
    annotates only what the camera sees.

    Required keys: ``points``, ``images``. Modified key: ``points``. Added key:
    ``num_fov_dropped_points``.

    Args:
        cam: Camera whose field of view is kept.
    """

    def __init__(self, cam: str = 'CAM2') -> None:
        self.cam = cam

    def transform(self, results: dict) -> dict:
        """Filter ``results['points']`` (see the class docstring)."""
        source = results.get('lidar_path', results.get('sample_idx', '?'))
        applied = [k for k in _AUGMENTATION_KEYS if k in results]
        if applied:
            raise InvalidInputError(
                f'{source}: CameraFOVFilter must come before the geometric augmentations in '
                f'the pipeline (found {", ".join(applied)}): the calibration describes the '
                f'points as loaded'
            )
        try:
            cam = results['images'][self.cam]
            lidar2cam, cam2img = cam['lidar2cam'], cam['cam2img']
            shape = (int(cam['height']), int(cam['width']))
        except (KeyError, TypeError, ValueError) as err:
            raise InvalidInputError(
                f'{source}: CameraFOVFilter needs images.{self.cam} with lidar2cam, cam2img, '
                f'height and width ({err!r})'
            ) from None
        points = results['points']
        keep = points_in_camera_fov(points.coord.numpy(), lidar2cam, cam2img, shape)
        results['points'] = points[keep]
        results['num_fov_dropped_points'] = int((~keep).sum())
        return results

    def __repr__(self) -> str:
        return f'{type(self).__name__}(cam={self.cam!r})'
