"""Camera-view pictures: boxes and points of the point sensor projected into ``image_2``.

Geometry: box corners come from mmdet3d's ``LiDARInstance3DBoxes`` (sensor frame), points and
corners go to the rectified camera frame with the frame's ``lidar2cam`` (``R0_rect @
Tr_velo_to_cam``) and into pixels with ``cam2img`` (P2) through
:func:`t2r_plugin.io.geometry.project_points` /
:func:`~t2r_plugin.io.geometry.project_segments`, the one projection of the tree. What is
behind the camera is never projected: points there are left out, and box edges that reach
behind it are cut at the near plane first (a point behind the camera would land mirrored on
the wrong side of the image). What falls outside the image is cut at its border
(:func:`clip_segments_to_image`).
"""

from __future__ import annotations

import os
from typing import Optional, Sequence, Tuple

import numpy as np
import torch
from mmdet3d.structures import LiDARInstance3DBoxes

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.geometry import NEAR_PLANE, project_points, project_segments
from t2r_plugin.visualization.boxes import BoxLayer, place_labels


def _box_edges() -> Tuple[np.ndarray, np.ndarray]:
    """The 12 edges and the 2 front-face diagonals of a box.

    Pairs of corner indices of ``LiDARInstance3DBoxes.corners``, derived from the structure's
    own corner order.
    """
    unit = LiDARInstance3DBoxes(torch.tensor([[0.0, 0.0, -1.0, 2.0, 2.0, 2.0, 0.0]]))
    signs = np.sign(unit.corners[0].numpy())  # (8, 3): -1 / +1 per axis (the box is centred)
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if (signs[i] != signs[j]).sum() == 1]
    front = [i for i in range(8) if signs[i, 0] > 0]  # local +x: the heading
    diagonals = [
        (i, j)
        for k, i in enumerate(front)
        for j in front[k + 1 :]
        if (signs[i] != signs[j]).sum() == 2
    ]
    return np.array(edges), np.array(diagonals)


#: (12, 2) box edges and (2, 2) diagonals of the front face (which marks the heading).
BOX_EDGES, FRONT_DIAGONALS = _box_edges()


def to_camera(xyz: np.ndarray, lidar2cam: np.ndarray) -> np.ndarray:
    """(..., 3) sensor-frame points (m) in the rectified camera frame with a 4x4 ``lidar2cam``."""
    xyz = np.asarray(xyz, dtype=np.float64)
    mat = np.asarray(lidar2cam, dtype=np.float64)
    return xyz @ mat[:3, :3].T + mat[:3, 3]


def project_points_to_image(
    points: np.ndarray,
    lidar2cam: np.ndarray,
    cam2img: np.ndarray,
    image_shape: Tuple[int, int],
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels of the points that are in front of the camera and inside the image.

    Args:
        points: (N, C >= 3) sensor-frame points (m).
        lidar2cam: (4, 4) sensor -> rectified camera.
        cam2img: (4, 4) or (3, 4) P2.
        image_shape: (height, width) px.

    Returns:
        ``(uv, depth, index)``: (K, 2) pixel coordinates (x right, y down; pixel centres at
        integers), (K,) camera depth (m) and (K,) indices into ``points``.
    """
    cam = to_camera(np.asarray(points)[:, :3], lidar2cam)
    front = np.nonzero(cam[:, 2] >= NEAR_PLANE)[0]
    uv = project_points(cam[front], cam2img)
    height, width = image_shape
    inside = (
        (uv[:, 0] >= -0.5)
        & (uv[:, 0] < width - 0.5)
        & (uv[:, 1] >= -0.5)
        & (uv[:, 1] < height - 0.5)
    )
    return uv[inside], cam[front[inside], 2], front[inside]


def clip_segments_to_image(
    start: np.ndarray, end: np.ndarray, image_shape: Tuple[int, int]
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut 2D segments at the image border (Liang-Barsky).

    Args:
        start: (N, 2) first end points (px); NaN rows are invisible.
        end: (N, 2) second end points (px).
        image_shape: (height, width) px; the image spans [-0.5, width - 0.5] x
            [-0.5, height - 0.5].

    Returns:
        ``(start, end, inside)``: the cut segments and the (N,) mask of segments with a part
        inside the image (the others are NaN).
    """
    height, width = image_shape
    p0 = np.asarray(start, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(end, dtype=np.float64).reshape(-1, 2) - p0
    lo, hi = np.zeros(len(p0)), np.ones(len(p0))
    ok = np.isfinite(p0).all(1) & np.isfinite(d).all(1)
    bounds = ((0, -0.5, width - 0.5), (1, -0.5, height - 0.5))
    with np.errstate(divide='ignore', invalid='ignore'):
        for axis, low, high in bounds:
            for p, q in ((-d[:, axis], p0[:, axis] - low), (d[:, axis], high - p0[:, axis])):
                parallel = p == 0
                ok &= ~(parallel & (q < 0))  # parallel to this border and outside it
                t = q / p
                lo = np.where(~parallel & (p < 0), np.maximum(lo, t), lo)
                hi = np.where(~parallel & (p > 0), np.minimum(hi, t), hi)
    ok &= lo <= hi
    a = p0 + lo[:, None] * d
    b = p0 + hi[:, None] * d
    a[~ok] = np.nan
    b[~ok] = np.nan
    return a, b, ok


def box_segments_in_image(
    boxes: LiDARInstance3DBoxes,
    lidar2cam: np.ndarray,
    cam2img: np.ndarray,
    image_shape: Tuple[int, int],
) -> Tuple[np.ndarray, np.ndarray]:
    """The visible edges (and front diagonals) of sensor-frame boxes in the image.

    Returns:
        ``(segments, visible)``: (N, 14, 2, 2) pixel end points of the 12 edges and 2 front-face
        diagonals, cut at the near plane and at the image border (NaN where invisible), and the
        (N, 14) visibility mask.
    """
    corners = to_camera(boxes.corners.cpu().numpy(), lidar2cam)  # (N, 8, 3)
    pairs = np.concatenate([BOX_EDGES, FRONT_DIAGONALS])
    a, b, front = project_segments(corners[:, pairs[:, 0]], corners[:, pairs[:, 1]], cam2img)
    shape = a.shape[:2]
    a, b, inside = clip_segments_to_image(a.reshape(-1, 2), b.reshape(-1, 2), image_shape)
    visible = front.reshape(-1) & inside
    segments = np.stack([a, b], axis=1).reshape(*shape, 2, 2)
    return segments, visible.reshape(shape)


def load_image(path: str) -> np.ndarray:
    """An ``image_2`` file as (H, W, 3) uint8 RGB.

    Raises:
        InvalidInputError: The file is missing or not an image.
    """
    if not os.path.isfile(path):
        raise InvalidInputError(f'{path}: image file not found')
    try:
        from PIL import Image

        with Image.open(path) as img:
            return np.asarray(img.convert('RGB'))
    except Exception as err:  # PIL raises many types for broken files
        raise InvalidInputError(f'{path}: cannot read the image ({err})') from None


def draw_camera(
    ax,
    image: np.ndarray,
    points: np.ndarray,
    layers: Sequence[BoxLayer],
    lidar2cam: np.ndarray,
    cam2img: np.ndarray,
    colours=None,
    lidar_points: Optional[np.ndarray] = None,
):
    """Draw the image, the projected points and box layers into ``ax``.

    Args:
        ax: Matplotlib axes.
        image: (H, W, 3) uint8 RGB camera image.
        points: (N, C) sensor-frame points.
        layers: Box layers (:func:`~t2r_plugin.visualization.boxes.box_layers`).
        lidar2cam: (4, 4) sensor -> rectified camera.
        cam2img: (4, 4) or (3, 4) P2.
        colours: :class:`~t2r_plugin.visualization.bev.ColourScale` of the points (the BEV's,
            so both views share one colour bar); None draws them white.
        lidar_points: (L, C) a second, LiDAR cloud in the same frame: small dots of
            :data:`~t2r_plugin.visualization.bev.LIDAR_COLOUR` under ``points``.

    Returns:
        Per layer the (N, 2) label anchors (top of each visible box; NaN: not visible), for
        :func:`label_camera`.
    """
    from matplotlib.collections import LineCollection

    height, width = image.shape[:2]
    ax.imshow(image, interpolation='bilinear')
    if lidar_points is not None and len(lidar_points):
        from t2r_plugin.visualization.bev import LIDAR_COLOUR, LIDAR_SIZE

        uv, _, _ = project_points_to_image(lidar_points, lidar2cam, cam2img, (height, width))
        ax.scatter(uv[:, 0], uv[:, 1], c=LIDAR_COLOUR, s=LIDAR_SIZE, linewidths=0, zorder=1.9)
    if len(points):
        uv, depth, index = project_points_to_image(points, lidar2cam, cam2img, (height, width))
        order = np.argsort(-depth)  # far points first, near ones on top
        style = dict(s=9, linewidths=0.3, edgecolors='black', zorder=2)
        if colours is not None:
            ax.scatter(
                uv[order, 0],
                uv[order, 1],
                c=colours.values[index[order]],
                cmap=colours.cmap,
                vmin=colours.vmin,
                vmax=colours.vmax,
                **style,
            )
        else:
            ax.scatter(uv[order, 0], uv[order, 1], c='white', **style)
    anchors = []
    for layer in layers:
        if not len(layer.boxes):  # an empty layer (in the legend with 0 boxes)
            anchors.append(np.zeros((0, 2)))
            continue
        segments, visible = box_segments_in_image(layer.boxes, lidar2cam, cam2img, (height, width))
        lines = segments[visible]
        if len(lines):
            ax.add_collection(
                LineCollection(
                    lines, colors=layer.colour, linewidths=1.4, linestyles=layer.linestyle, zorder=3
                )
            )
        where = np.full((len(segments), 2), np.nan)
        for i in np.nonzero(visible.any(1))[0]:
            ends = segments[i][visible[i]].reshape(-1, 2)
            top = ends[np.argmin(ends[:, 1])]
            where[i] = (np.clip(top[0], 0, width - 1), max(top[1], 12.0))
        anchors.append(where)
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_axis_off()
    return anchors


def label_camera(ax, layers: Sequence[BoxLayer], anchors: Sequence[np.ndarray]) -> None:
    """Write the layers' texts above their boxes, none overlapping (after the layout is final)."""
    ax.apply_aspect()
    for layer, where in zip(layers, anchors):
        place_labels(ax, where, layer.texts, layer.colour, below=False)


def has_camera(image: Optional[np.ndarray], lidar2cam, cam2img) -> bool:
    """Whether a camera view can be drawn (an image and both matrices)."""
    if image is None:
        return False
    if lidar2cam is None or cam2img is None:
        raise ValueError(
            'a camera view needs the calibration (lidar2cam and cam2img) with the image'
        )
    return True
