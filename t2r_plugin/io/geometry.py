"""Camera geometry of KITTI boxes (numpy only): angles, corners, projection, clipping.

Shared by the writers of image boxes (conversion, inference output, the synthetic writer):
:func:`wrap_angle`, :func:`observation_angle`, :func:`camera_box_corners` and
:func:`image_boxes` (projection with P2, near-plane clipping, clipping to the image); and
:func:`project_segments` (box edges cut at the near plane) for the camera pictures of
:mod:`t2r_plugin.visualization`. Coordinates are KITTI's rectified camera frame (x right,
y down, z forward, metres); P2 is the 3x4 (or 4x4) projection matrix.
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
