"""Camera geometry of KITTI boxes (numpy only): angles, corners, frames, projection, clipping.

Shared by the writers of image boxes (conversion, inference output, the synthetic writer):
:func:`wrap_angle`, :func:`observation_angle`, :func:`camera_box_corners` and
:func:`image_boxes` (projection with P2, near-plane clipping, clipping to the image); and
:func:`project_segments` (box edges cut at the near plane) for the camera pictures of
:mod:`t2r_plugin.visualization`. :func:`camera_to_sensor_boxes` and
:func:`sensor_to_camera_boxes` are the one camera <-> point-sensor box conversion of the
datasets, the evaluation and the inferencer. Coordinates are KITTI's rectified camera frame
(x right, y down, z forward, metres); P2 is the 3x4 (or 4x4) projection matrix.
"""

from __future__ import annotations

import math
from typing import Tuple

import numpy as np

#: Nearest depth (m) in front of the camera that is projected; box parts closer than this are
#: cut off before projection, so boxes reaching behind the camera still get a finite image box.
NEAR_PLANE = 0.01


def wrap_angle(angle):
    """Wrap angles (rad) to [-pi, pi); a float for a float, an array for an array."""
    if isinstance(angle, (int, float)):
        return (angle + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def observation_angle(rotation_y, x, z):
    """KITTI's alpha, ``wrap(rotation_y - atan2(x, z))`` (rad), of boxes at camera (x, z)."""
    if isinstance(rotation_y, (int, float)):
        return wrap_angle(rotation_y - math.atan2(x, z))
    return wrap_angle(np.asarray(rotation_y) - np.arctan2(x, z))


def camera_box_corners(
    location: np.ndarray, dimensions: np.ndarray, rotation_y: np.ndarray
) -> np.ndarray:
    """Corners of KITTI camera boxes (mmdet3d's ``CameraInstance3DBoxes.corners`` geometry).

    Args:
        location: (N, 3) bottom centres x, y, z in the rectified camera frame (m).
        dimensions: (N, 3) sizes l, h, w (m) along the box's x, y (down) and z axes.
        rotation_y: (N,) yaw around the camera y axis (rad).

    Returns:
        (N, 8, 3) corners (m), float64.
    """
    loc = np.asarray(location, dtype=np.float64).reshape(-1, 3)
    dims = np.asarray(dimensions, dtype=np.float64).reshape(-1, 3)
    ry = np.asarray(rotation_y, dtype=np.float64).reshape(-1)
    unit = np.array(
        [[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-1.0, 0.0) for sz in (-0.5, 0.5)]
    )  # bottom centre origin
    local = dims[:, None, :] * unit[None]  # (N, 8, 3)
    cos, sin = np.cos(ry)[:, None], np.sin(ry)[:, None]
    x = cos * local[..., 0] + sin * local[..., 2]
    z = -sin * local[..., 0] + cos * local[..., 2]
    return np.stack([x, local[..., 1], z], axis=-1) + loc[:, None, :]


def _upright_rotation(lidar2cam: np.ndarray) -> np.ndarray:
    """The 3x3 part of ``lidar2cam``, checked to map the sensor's up (z) near the camera's -y.

    A yaw is a turn about the vertical: between frames whose vertical axes are far apart (an
    identity or transposed ``Tr_velo_to_cam``) it has no meaning, and converting would give a
    silently wrong number.
    """
    rot = np.asarray(lidar2cam, dtype=np.float64)[:3, :3]
    up = rot @ np.array([0.0, 0.0, 1.0])  # the sensor's z axis in the camera frame
    if not -up[1] >= math.cos(math.radians(45.0)) * np.linalg.norm(up):
        raise ValueError(
            f'lidar2cam rotation {rot.round(4).tolist()} does not map the sensor z axis (up) '
            f'within 45 degrees of the camera -y axis: not a camera / point-sensor calibration'
        )
    return rot


def sensor_to_camera_yaw(yaw, lidar2cam: np.ndarray) -> np.ndarray:
    """Camera ``rotation_y`` (rad) of sensor-frame headings ``yaw`` (rad, about the sensor z).

    The heading vector ``(cos yaw, sin yaw, 0)`` is turned into the camera frame and its
    direction in the camera's ground plane (x, z) is the camera heading
    ``(cos ry, 0, -sin ry)``; so the yaw follows every rotation of the frames against each
    other, their turn about the vertical axis included. For frames that differ by a turn about
    the vertical only this is mmdet3d's ``convert_to(..., correct_yaw=True)``; it is also how
    the synthetic generator writes its labels. :func:`camera_to_sensor_yaw` is its exact
    inverse.

    Args:
        yaw: (N,) yaws in the sensor frame (rad).
        lidar2cam: (4, 4) or (3, 4) sensor -> rectified camera; only its 3x3 part is used.

    Returns:
        (N,) ``rotation_y`` (rad) in [-pi, pi), float64.

    Raises:
        ValueError: As :func:`camera_to_sensor_yaw`.
    """
    rot = _upright_rotation(lidar2cam)
    yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
    heading = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1) @ rot.T
    return wrap_angle(np.arctan2(-heading[:, 2], heading[:, 0]))


def camera_to_sensor_yaw(rotation_y, lidar2cam: np.ndarray) -> np.ndarray:
    """Sensor-frame yaws (rad) of camera ``rotation_y``: inverse of :func:`sensor_to_camera_yaw`.

    The sensor heading is the horizontal direction of the sensor frame that lies in the
    camera's vertical plane through the camera heading ``d = (cos ry, 0, -sin ry)``: it is
    perpendicular to ``R^T n`` with ``n = d x y_cam = (sin ry, 0, cos ry)`` the plane's normal
    and ``R`` the rotation of ``lidar2cam`` (the transpose, not the inverse, keeps this the
    exact inverse for a calibration that is not quite orthonormal), and points along ``d``.
    When the frames differ by a turn about the vertical only, this is turning ``d`` into the
    sensor frame (mmdet3d's ``correct_yaw=True``); with a tilt the two differ by about the
    square of the tilt (1.5e-4 rad on a synthetic calibration's ~0.9 degree tilt), and only
    this one round-trips.

    Args:
        rotation_y: (N,) yaws about the camera y axis (rad).
        lidar2cam: (4, 4) or (3, 4) sensor -> rectified camera; only its 3x3 part is used.

    Returns:
        (N,) sensor-frame yaws (rad) in [-pi, pi), float64.

    Raises:
        ValueError: If the calibration's vertical axes are not within 45 degrees of each
            other (the camera's y axis must point down in the sensor frame).
    """
    rot = _upright_rotation(lidar2cam)
    ry = np.asarray(rotation_y, dtype=np.float64).reshape(-1)
    zero = np.zeros_like(ry)
    normal = np.stack([np.sin(ry), zero, np.cos(ry)], axis=1) @ rot  # (R^T n)^T
    heading = np.stack([-normal[:, 1], normal[:, 0], zero], axis=1)  # z x (R^T n)
    forward = np.stack([np.cos(ry), zero, -np.sin(ry)], axis=1) @ rot  # d in the sensor frame
    flip = (heading * forward).sum(axis=1) < 0
    heading[flip] *= -1.0
    return wrap_angle(np.arctan2(heading[:, 1], heading[:, 0]))


def camera_to_sensor_boxes(boxes_cam: np.ndarray, lidar2cam: np.ndarray) -> np.ndarray:
    """KITTI camera boxes in the point-sensor frame (mmdet3d's LiDAR box layout).

    The bottom centre goes through ``inv(lidar2cam)``, the sizes are reordered and the yaw is
    :func:`camera_to_sensor_yaw`, so the boxes turn with the frame (mmdet3d's default
    ``convert_to`` takes the yaw as ``-ry - pi/2`` whatever the calibration's rotation).
    :func:`sensor_to_camera_boxes` is the exact inverse.

    Args:
        boxes_cam: (N, 7) ``x, y, z, l, h, w, rotation_y``: bottom centre in the rectified
            camera frame (m), sizes (m), yaw about the camera y axis (rad).
        lidar2cam: (4, 4) sensor -> rectified camera.

    Returns:
        (N, 7) float64 ``x, y, z, l, w, h, yaw``: bottom centre in the sensor frame (m), sizes
        (m), yaw about the sensor z axis (rad).

    Raises:
        ValueError: A calibration that is not upright (:func:`camera_to_sensor_yaw`).
    """
    boxes = np.asarray(boxes_cam, dtype=np.float64).reshape(-1, 7)
    cam2lidar = np.linalg.inv(np.asarray(lidar2cam, dtype=np.float64))
    centre = boxes[:, :3] @ cam2lidar[:3, :3].T + cam2lidar[:3, 3]
    yaw = camera_to_sensor_yaw(boxes[:, 6], lidar2cam)
    return np.concatenate([centre, boxes[:, [3, 5, 4]], yaw[:, None]], axis=1)


def sensor_to_camera_boxes(boxes: np.ndarray, lidar2cam: np.ndarray) -> np.ndarray:
    """Point-sensor boxes as KITTI camera boxes, the exact inverse of camera_to_sensor_boxes.

    Args:
        boxes: (N, 7) ``x, y, z, l, w, h, yaw``: bottom centre in the sensor frame (m), sizes
            (m), yaw about the sensor z axis (rad).
        lidar2cam: (4, 4) sensor -> rectified camera.

    Returns:
        (N, 7) float64 ``x, y, z, l, h, w, rotation_y`` in the rectified camera frame.

    Raises:
        ValueError: A calibration that is not upright (:func:`camera_to_sensor_yaw`).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    rt = np.asarray(lidar2cam, dtype=np.float64)
    centre = boxes[:, :3] @ rt[:3, :3].T + rt[:3, 3]
    ry = sensor_to_camera_yaw(boxes[:, 6], rt)
    return np.concatenate([centre, boxes[:, [3, 5, 4]], ry[:, None]], axis=1)


def project_points(points: np.ndarray, P2: np.ndarray) -> np.ndarray:  # noqa: N803
    """Pixel coordinates (..., 2) of camera-frame points (..., 3) under P2 (3x4 or 4x4)."""
    points = np.asarray(points, dtype=np.float64)
    proj = np.asarray(P2, dtype=np.float64)[:3, :4]
    homogeneous = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1)
    uvw = homogeneous @ proj.T
    return uvw[..., :2] / uvw[..., 2:3]


def image_box_extent(corners: np.ndarray, P2: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:  # noqa: N803
    """Unclipped image extent of the part of each box in front of :data:`NEAR_PLANE`.

    The projected points are the corners in front of the plane plus the points where the
    segments between corners cross it: their image is the exact image of the visible part
    (interior points never widen the extent).

    Args:
        corners: (N, 8, 3) box corners in the rectified camera frame (m).
        P2: (3, 4) or (4, 4) projection matrix.

    Returns:
        ``(extent, visible)``: (N, 4) x1, y1, x2, y2 (px; +-inf where nothing is visible) and
        an (N,) mask of boxes with a part in front of the plane.
    """
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 8, 3)
    ia, ib = np.triu_indices(8, k=1)
    cut, crosses = _near_plane_cut(corners[:, ia], corners[:, ib])  # (N, 28, 3), (N, 28)
    points = np.concatenate([corners, cut], axis=1)  # (N, 36, 3)
    usable = np.concatenate([corners[..., 2] >= NEAR_PLANE, crosses], axis=1)
    with np.errstate(divide='ignore', invalid='ignore'):
        uv = project_points(points, P2)
    lo = np.where(usable[..., None], uv, np.inf).min(axis=1)
    hi = np.where(usable[..., None], uv, -np.inf).max(axis=1)
    return np.concatenate([lo, hi], axis=1), usable.any(axis=1)


def _near_plane_cut(pa: np.ndarray, pb: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Where the segments ``pa``-``pb`` (..., 3) cross the plane z = :data:`NEAR_PLANE`.

    Returns:
        ``(cut, crosses)``: (..., 3) crossing points (meaningless where not crossing) and the
        (...) mask of segments with one end on each side of the plane.
    """
    za, zb = pa[..., 2], pb[..., 2]
    crosses = (za - NEAR_PLANE) * (zb - NEAR_PLANE) < 0
    with np.errstate(divide='ignore', invalid='ignore'):
        t = np.where(crosses, (NEAR_PLANE - za) / (zb - za), 0.0)
    cut = pa + t[..., None] * (pb - pa)
    cut[..., 2] = NEAR_PLANE
    return cut, crosses


def project_segments(
    start: np.ndarray,
    end: np.ndarray,
    P2: np.ndarray,  # noqa: N803
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel end points of camera-frame segments, cut at :data:`NEAR_PLANE` first.

    A segment with one end behind the plane is shortened to the part in front of it, so an
    edge reaching behind the camera is drawn up to where it leaves the view instead of through
    infinity (projecting a point behind the camera flips it to the wrong side of the image).

    Args:
        start: (..., 3) first end points in the rectified camera frame (m).
        end: (..., 3) second end points (m).
        P2: (3, 4) or (4, 4) projection matrix.

    Returns:
        ``(uv_start, uv_end, visible)``: (..., 2) pixel coordinates of the (cut) end points
        and the (...) mask of segments with a part in front of the plane (the coordinates of
        the others are NaN).
    """
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    cut, crosses = _near_plane_cut(start, end)
    front_a = start[..., 2] >= NEAR_PLANE
    front_b = end[..., 2] >= NEAR_PLANE
    visible = (front_a & front_b) | crosses
    a = np.where((crosses & ~front_a)[..., None], cut, start)
    b = np.where((crosses & ~front_b)[..., None], cut, end)
    with np.errstate(divide='ignore', invalid='ignore'):
        uv_a, uv_b = project_points(a, P2), project_points(b, P2)
    uv_a[~visible] = np.nan
    uv_b[~visible] = np.nan
    return uv_a, uv_b, visible


def clip_image_boxes(boxes: np.ndarray, image_shape: Tuple[int, int]) -> np.ndarray:
    """Clip (N, 4) image boxes to the pixel grid: x in [0, width - 1], y in [0, height - 1].

    KITTI image boxes are 0-based pixel coordinates, so the last column is ``width - 1``.
    """
    height, width = image_shape
    out = np.array(boxes, dtype=np.float64).reshape(-1, 4)
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0.0, width - 1)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0.0, height - 1)
    return out


def image_boxes(
    corners: np.ndarray,
    P2: np.ndarray,  # noqa: N803
    image_shape: Tuple[int, int],
) -> Tuple[np.ndarray, np.ndarray]:
    """Image boxes of 3D boxes: the projected visible part, clipped to the image.

    Args:
        corners: (N, 8, 3) box corners in the rectified camera frame (m).
        P2: (3, 4) or (4, 4) projection matrix.
        image_shape: (height, width) in px.

    Returns:
        ``(bbox, valid)``: (N, 4) x1, y1, x2, y2 clipped by :func:`clip_image_boxes` (zeros
        where not valid) and an (N,) mask of boxes whose projection overlaps the image
        (mmdet3d's KITTI rule: x1 < width, y1 < height, x2 > 0, y2 > 0).
    """
    extent, visible = image_box_extent(corners, P2)
    height, width = image_shape
    valid = (
        visible
        & (extent[:, 0] < width)
        & (extent[:, 1] < height)
        & (extent[:, 2] > 0)
        & (extent[:, 3] > 0)
    )
    bbox = clip_image_boxes(np.where(valid[:, None], extent, 0.0), image_shape)
    return bbox, valid
