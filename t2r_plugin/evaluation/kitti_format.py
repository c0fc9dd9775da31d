"""Predictions and ground truth <-> KITTI label lines (the VoD devkit's input format).

A KITTI *annotation* here is a dict of numpy arrays for one frame, the layout the official
VoD devkit builds from a label file (so :mod:`t2r_plugin.evaluation.vod_eval` consumes it
directly)::

    name        (N,)   str     class name as written in the file
    truncated   (N,)   float
    occluded    (N,)   int
    alpha       (N,)   float   observation angle (rad)
    bbox        (N, 4) float   image box x1, y1, x2, y2 (px)
    dimensions  (N, 3) float   l, h, w (m)   -- the file stores h, w, l
    location    (N, 3) float   bottom centre x, y, z in the rectified camera frame (m)
    rotation_y  (N,)   float   yaw around the camera y axis (rad)
    score       (N,)   float   16th column; 0 when the file has 15 columns

Text I/O is plain numpy. The conversion of network outputs uses mmdet3d's box structures
(``Box3DMode`` conversion, ``CameraInstance3DBoxes.corners``, ``points_cam2img``); those are
imported inside the two conversion functions so that reading label folders (``t2r eval``)
does not pull in torch and mmdet3d.
"""
from __future__ import annotations

import math
import os
from typing import Dict, Iterable, List, Sequence, Tuple, Union

import numpy as np

from t2r_plugin.datasets.errors import Talk2RadarDataError

Annotation = Dict[str, np.ndarray]

#: Column names of a KITTI label line (the 16th, ``score``, only in predictions).
LABEL_COLUMNS = ('type', 'truncated', 'occluded', 'alpha', 'x1', 'y1', 'x2', 'y2', 'h', 'w',
                 'l', 'x', 'y', 'z', 'rotation_y', 'score')

#: Nearest depth (m) in front of the camera that is projected; box parts closer than this are
#: cut off before projection, so boxes reaching behind the camera still get a finite image box.
NEAR_PLANE = 0.01


def empty_annotation() -> Annotation:
    """Return an annotation with no objects (all arrays of length 0)."""
    return dict(
        name=np.zeros(0, dtype='<U32'), truncated=np.zeros(0), occluded=np.zeros(0, np.int64),
        alpha=np.zeros(0), bbox=np.zeros((0, 4)), dimensions=np.zeros((0, 3)),
        location=np.zeros((0, 3)), rotation_y=np.zeros(0), score=np.zeros(0))


def _annotation_from_rows(names: List[str], rows: np.ndarray) -> Annotation:
    """Build an annotation from names and an (N, 15) float array of columns 1..15."""
    if not names:
        return empty_annotation()
    return dict(
        name=np.array(names),
        truncated=rows[:, 0].copy(),
        occluded=rows[:, 1].astype(np.int64),
        alpha=rows[:, 2].copy(),
        bbox=rows[:, 3:7].copy(),
        dimensions=rows[:, [9, 7, 8]].copy(),      # file h, w, l -> l, h, w
        location=rows[:, 10:13].copy(),
        rotation_y=rows[:, 13].copy(),
        score=rows[:, 14].copy())


def parse_label_lines(lines: Iterable[str], source: str = '<lines>',
                      prediction: bool = False) -> Tuple[Annotation, bool]:
    """Parse KITTI label lines.

    Blank lines are skipped. Every other line needs 15 columns (16 with a score), separated by
    whitespace. In a prediction file all lines must agree on whether they carry the score.

    Args:
        lines: The lines of one label file.
        source: Name used in error messages (usually the file path).
        prediction: Whether these are predictions (enforces a consistent score column).

    Returns:
        ``(annotation, has_score)``; ``has_score`` is True when the lines carry the 16th column.

    Raises:
        Talk2RadarDataError: On a malformed line (with the line number), a non-numeric field,
            a NaN or infinite value, or a non-integer occlusion level.
    """
    names: List[str] = []
    rows: List[List[float]] = []
    widths = set()
    for lineno, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) not in (15, 16):
            raise Talk2RadarDataError(
                f'{source}:{lineno}: malformed KITTI label line, expected 15 columns '
                f'(16 with a score), got {len(fields)}: {line.strip()!r}')
        widths.add(len(fields))
        if prediction and len(widths) > 1:
            raise Talk2RadarDataError(
                f'{source}:{lineno}: prediction file mixes lines with and without the '
                f'16th (score) column')
        values = []
        for col, text in zip(LABEL_COLUMNS[1:], fields[1:]):
            try:
                value = float(text)
            except ValueError:
                raise Talk2RadarDataError(
                    f'{source}:{lineno}: column {col!r} is not a number: {text!r}') from None
            if not math.isfinite(value):
                raise Talk2RadarDataError(f'{source}:{lineno}: column {col!r} is {text}')
            values.append(value)
        if values[1] != int(values[1]):
            raise Talk2RadarDataError(
                f'{source}:{lineno}: occlusion level must be an integer, got {fields[2]!r}')
        if len(values) == 14:
            values.append(0.0)
        names.append(fields[0])
        rows.append(values)
    has_score = widths == {16}
    return _annotation_from_rows(names, np.array(rows, dtype=np.float64).reshape(-1, 15)), \
        has_score


def read_label_file(path: Union[str, os.PathLike],
                    prediction: bool = False) -> Tuple[Annotation, bool]:
    """Read one KITTI label file; see :func:`parse_label_lines` for the rules and the return."""
    with open(path, 'r') as f:
        return parse_label_lines(f, source=str(path), prediction=prediction)


def format_label_lines(anno: Annotation, with_score: bool = True) -> List[str]:
    """Format an annotation as KITTI label lines (h, w, l order in the file).

    Geometry is written with 4 decimals, the score with 6. Evaluating the parsed lines gives
    exactly what the official devkit computes on the written file.
    """
    lines = []
    for i in range(len(anno['name'])):
        l, h, w = anno['dimensions'][i]
        x, y, z = anno['location'][i]
        x1, y1, x2, y2 = anno['bbox'][i]
        line = (f"{anno['name'][i]} {anno['truncated'][i]:.2f} {int(anno['occluded'][i])} "
                f"{anno['alpha'][i]:.4f} {x1:.4f} {y1:.4f} {x2:.4f} {y2:.4f} "
                f"{h:.4f} {w:.4f} {l:.4f} {x:.4f} {y:.4f} {z:.4f} {anno['rotation_y'][i]:.4f}")
        if with_score:
            line += f" {anno['score'][i]:.6f}"
        lines.append(line)
    return lines


def write_label_file(path: Union[str, os.PathLike], anno: Annotation,
                     with_score: bool = True) -> None:
    """Write an annotation as a KITTI label file (an empty file for no objects)."""
    lines = format_label_lines(anno, with_score=with_score)
    with open(path, 'w') as f:
        f.write(''.join(line + '\n' for line in lines))


def round_trip(anno: Annotation, with_score: bool = True) -> Annotation:
    """Return the annotation as it reads back after :func:`write_label_file`."""
    return parse_label_lines(format_label_lines(anno, with_score), '<round trip>')[0]


def annotation_from_instances(instances: Sequence[dict], source: str) -> Annotation:
    """Build a ground-truth annotation from info-file instances (see docs/info_format.md).

    Args:
        instances: ``info['instances']``; each needs ``name``, ``bbox``, ``bbox_3d``
            (camera ``x, y, z, l, h, w, ry``), ``truncated``, ``occluded`` and ``alpha``.
        source: Names the info file and sample in error messages.
    """
    if len(instances) == 0:
        return empty_annotation()
    names, rows = [], []
    for k, inst in enumerate(instances):
        try:
            box3d = [float(v) for v in inst['bbox_3d']]
            bbox = [float(v) for v in inst['bbox']]
            row = [float(inst['truncated']), float(inst['occluded']), float(inst['alpha'])]
            name = str(inst['name'])
        except (KeyError, TypeError, ValueError) as err:
            raise Talk2RadarDataError(
                f'{source}: instance {k} lacks a valid field for evaluation ({err!r}); '
                f'needs name, bbox, bbox_3d, truncated, occluded, alpha') from None
        if len(box3d) != 7 or len(bbox) != 4:
            raise Talk2RadarDataError(
                f'{source}: instance {k} has bbox_3d of length {len(box3d)} (expected 7) '
                f'or bbox of length {len(bbox)} (expected 4)')
        x, y, z, l, h, w, ry = box3d
        row += bbox + [h, w, l, x, y, z, ry, float(inst.get('score', 0.0) or 0.0)]
        if not all(math.isfinite(v) for v in row):
            raise Talk2RadarDataError(f'{source}: instance {k} ({name}) has NaN/inf values')
        names.append(name)
        rows.append(row)
    return _annotation_from_rows(names, np.array(rows, dtype=np.float64))


def _wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _image_boxes(corners: np.ndarray, cam2img: np.ndarray,
                 image_size: Tuple[int, int]) -> Tuple[np.ndarray, np.ndarray]:
    """Project 3D box corners and return image boxes clipped to the image.

    The box parts in front of :data:`NEAR_PLANE` are projected: the corners there plus the
    points where the segments between corners cross the plane (their image is the exact image
    of the visible part, interior points never widen the extent).

    Args:
        corners: (N, 8, 3) corners in the rectified camera frame (m).
        cam2img: (4, 4) or (3, 4) projection matrix P2.
        image_size: (height, width) in px.

    Returns:
        ``(bbox, valid)``: (N, 4) x1, y1, x2, y2 clipped to the image and an (N,) mask of boxes
        whose projection overlaps the image (mmdet3d's KITTI rule).
    """
    from mmdet3d.structures import points_cam2img  # noqa: deferred, see module docstring

    n = corners.shape[0]
    ia, ib = np.triu_indices(8, k=1)
    pa, pb = corners[:, ia], corners[:, ib]                              # (N, 28, 3)
    za, zb = pa[..., 2], pb[..., 2]
    crosses = (za - NEAR_PLANE) * (zb - NEAR_PLANE) < 0
    with np.errstate(divide='ignore', invalid='ignore'):
        t = np.where(crosses, (NEAR_PLANE - za) / (zb - za), 0.0)
    cut = pa + t[..., None] * (pb - pa)
    cut[..., 2] = NEAR_PLANE
    points = np.concatenate([corners, cut], axis=1)                      # (N, 36, 3)
    usable = np.concatenate([corners[..., 2] >= NEAR_PLANE, crosses], axis=1)
    uv = points_cam2img(points.reshape(-1, 3), np.asarray(cam2img, dtype=np.float64))
    uv = np.asarray(uv).reshape(n, -1, 2)
    lo = np.where(usable[..., None], uv, np.inf).min(axis=1)
    hi = np.where(usable[..., None], uv, -np.inf).max(axis=1)
    bbox = np.concatenate([lo, hi], axis=1)
    height, width = image_size
    valid = (usable.any(axis=1) & (bbox[:, 0] < width) & (bbox[:, 1] < height)
             & (bbox[:, 2] > 0) & (bbox[:, 3] > 0))
    bbox = np.where(valid[:, None], bbox, 0.0)
    bbox[:, [0, 2]] = np.clip(bbox[:, [0, 2]], 0, width)
    bbox[:, [1, 3]] = np.clip(bbox[:, [1, 3]], 0, height)
    return bbox, valid


def predictions_to_annotation(bboxes_3d, scores, labels, class_names: Sequence[str],
                              lidar2cam: np.ndarray, cam2img: np.ndarray,
                              image_size: Tuple[int, int],
                              source: str = '<predictions>') -> Annotation:
    """Convert one sample's 3D detections to a KITTI annotation in the camera frame.

    Boxes are converted with mmdet3d's ``convert_to(Box3DMode.CAM, lidar2cam)``; the image box
    is the projection of the box with P2, clipped to the image. Boxes whose projection misses
    the image entirely are dropped (mmdet3d's KITTI rule); alpha is ``ry - atan2(x, z)``.

    Args:
        bboxes_3d: ``BaseInstance3DBoxes`` (LiDAR/point-sensor or camera boxes), N boxes.
        scores: (N,) scores.
        labels: (N,) indices into ``class_names``.
        class_names: The dataset's class names.
        lidar2cam: (4, 4) point sensor -> rectified camera.
        cam2img: (4, 4) or (3, 4) P2.
        image_size: (height, width) in px.
        source: Names the sample in error messages.

    Returns:
        The annotation (truncated and occluded 0), in the input order minus dropped boxes.
    """
    import torch
    from mmdet3d.structures import BaseInstance3DBoxes, Box3DMode, CameraInstance3DBoxes

    if not isinstance(bboxes_3d, BaseInstance3DBoxes):
        raise Talk2RadarDataError(f'{source}: bboxes_3d must be mmdet3d 3D boxes '
                                  f'(BaseInstance3DBoxes), got {type(bboxes_3d).__name__}')
    scores = np.asarray(scores.detach().cpu() if torch.is_tensor(scores) else scores,
                        dtype=np.float64).reshape(-1)
    labels = np.asarray(labels.detach().cpu() if torch.is_tensor(labels) else labels,
                        dtype=np.int64).reshape(-1)
    n = len(bboxes_3d)
    if len(scores) != n or len(labels) != n:
        raise Talk2RadarDataError(
            f'{source}: {n} boxes but {len(scores)} scores and {len(labels)} labels')
    if n == 0:
        return empty_annotation()
    if ((labels < 0) | (labels >= len(class_names))).any():
        raise Talk2RadarDataError(
            f'{source}: predicted labels {sorted(set(labels.tolist()))} out of range for '
            f'classes {list(class_names)}')
    if isinstance(bboxes_3d, CameraInstance3DBoxes):
        cam_boxes = bboxes_3d.clone()
    else:
        rt = torch.as_tensor(np.asarray(lidar2cam, dtype=np.float32),
                             device=bboxes_3d.tensor.device)
        cam_boxes = bboxes_3d.convert_to(Box3DMode.CAM, rt)
    cam_boxes = CameraInstance3DBoxes(cam_boxes.tensor[:, :7].detach().cpu().float())
    tensor = cam_boxes.tensor.numpy().astype(np.float64)
    if not (np.isfinite(tensor).all() and np.isfinite(scores).all()):
        raise Talk2RadarDataError(f'{source}: predicted boxes or scores contain NaN/inf')
    corners = cam_boxes.corners.numpy().astype(np.float64)
    bbox, valid = _image_boxes(corners, cam2img, image_size)
    tensor, bbox, scores, labels = tensor[valid], bbox[valid], scores[valid], labels[valid]
    loc, dims = tensor[:, :3], tensor[:, 3:6]
    ry = _wrap_angle(tensor[:, 6])
    alpha = _wrap_angle(ry - np.arctan2(loc[:, 0], loc[:, 2]))
    m = len(scores)
    if m == 0:
        return empty_annotation()
    return dict(
        name=np.array([class_names[k] for k in labels]), truncated=np.zeros(m),
        occluded=np.zeros(m, np.int64), alpha=alpha, bbox=bbox, dimensions=dims,
        location=loc, rotation_y=ry, score=scores)


def annotation_to_camera_boxes(anno: Annotation):
    """Return the annotation's 3D boxes as mmdet3d ``CameraInstance3DBoxes`` (x, y, z, l, h, w,
    ry; bottom centre), e.g. to draw label files or convert them to the point-sensor frame."""
    import torch
    from mmdet3d.structures import CameraInstance3DBoxes

    arr = np.concatenate([anno['location'], anno['dimensions'], anno['rotation_y'][:, None]], 1)
    return CameraInstance3DBoxes(torch.as_tensor(arr, dtype=torch.float32).reshape(-1, 7))
