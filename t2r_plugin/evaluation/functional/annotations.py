"""KITTI annotations for the evaluation: per-frame dicts of arrays <-> instances / predictions.

A KITTI *annotation* here is a dict of numpy arrays for one frame, the layout the official
VoD devkit builds from a label file (so :mod:`t2r_plugin.evaluation.functional.vod_eval` consumes it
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

Label text is read and written only by :mod:`t2r_plugin.io.kitti` (one rule set); this module
converts its :class:`~t2r_plugin.io.kitti.KittiObject` lines to and from annotations, builds
ground truth from info-file instances and converts network outputs. The conversion of network
outputs uses mmdet3d's box structures (the camera conversion is
:func:`t2r_plugin.io.geometry.sensor_to_camera_boxes`); they are imported inside
:func:`predictions_to_annotation`, so that reading label folders (``t2r eval``) does not pull
in torch and mmdet3d.
"""

from __future__ import annotations

import os
import warnings
from typing import Dict, List, Sequence, Tuple, Union

import numpy as np

from t2r_plugin.errors import EvaluationWarning, InvalidInputError
from t2r_plugin.io.geometry import (
    camera_box_corners,
    image_boxes,
    observation_angle,
    sensor_to_camera_boxes,
    wrap_angle,
)
from t2r_plugin.io.kitti import (
    GEOMETRY_DECIMALS,
    KittiObject,
    check_label_values,
    format_label_lines,
    parse_label_lines,
    read_label_file,
    write_label_file,
)

Annotation = Dict[str, np.ndarray]


def empty_annotation() -> Annotation:
    """Return an annotation with no objects (all arrays of length 0)."""
    return dict(
        name=np.zeros(0, dtype='<U32'),
        truncated=np.zeros(0),
        occluded=np.zeros(0, np.int64),
        alpha=np.zeros(0),
        bbox=np.zeros((0, 4)),
        dimensions=np.zeros((0, 3)),
        location=np.zeros((0, 3)),
        rotation_y=np.zeros(0),
        score=np.zeros(0),
    )


def annotation_from_objects(objects: Sequence[KittiObject]) -> Annotation:
    """The annotation of label lines (score 0 where a line has none)."""
    if len(objects) == 0:
        return empty_annotation()
    rows = np.array(
        [
            [
                o.truncated,
                o.occluded,
                o.alpha,
                *o.bbox,
                *o.dimensions,
                *o.location,
                o.rotation_y,
                0.0 if o.score is None else o.score,
            ]
            for o in objects
        ],
        dtype=np.float64,
    )
    return dict(
        name=np.array([o.name for o in objects]),
        truncated=rows[:, 0].copy(),
        occluded=rows[:, 1].astype(np.int64),
        alpha=rows[:, 2].copy(),
        bbox=rows[:, 3:7].copy(),
        dimensions=rows[:, [9, 7, 8]].copy(),  # file h, w, l -> l, h, w
        location=rows[:, 10:13].copy(),
        rotation_y=rows[:, 13].copy(),
        score=rows[:, 14].copy(),
    )


def annotation_to_objects(anno: Annotation) -> List[KittiObject]:
    """The label lines of an annotation (every object carries its score)."""
    objects = []
    for i in range(len(anno['name'])):
        length, height, width = (float(v) for v in anno['dimensions'][i])
        objects.append(
            KittiObject(
                name=str(anno['name'][i]),
                truncated=float(anno['truncated'][i]),
                occluded=int(anno['occluded'][i]),
                alpha=float(anno['alpha'][i]),
                bbox=[float(v) for v in anno['bbox'][i]],
                dimensions=[height, width, length],
                location=[float(v) for v in anno['location'][i]],
                rotation_y=float(anno['rotation_y'][i]),
                score=float(anno['score'][i]),
            )
        )
    return objects


def read_annotation(
    path: Union[str, os.PathLike], prediction: bool = False
) -> Tuple[Annotation, bool]:
    """Read one KITTI label file through :func:`t2r_plugin.io.kitti.read_label_file`.

    Args:
        path: The label file.
        prediction: Predictions: all lines must agree on the 16th (score) column.

    Returns:
        ``(annotation, has_score)``; ``has_score`` is True when the lines carry the 16th
        column.
    """
    objects = read_label_file(path, prediction=prediction)
    has_score = bool(objects) and all(o.score is not None for o in objects)
    return annotation_from_objects(objects), has_score


def write_annotation(
    path: Union[str, os.PathLike], anno: Annotation, with_score: bool = True
) -> None:
    """Write an annotation as a KITTI label file (an empty file for no objects)."""
    write_label_file(path, annotation_to_objects(anno), with_score=with_score)


def annotation_lines(anno: Annotation, with_score: bool = True) -> List[str]:
    """The KITTI label lines of an annotation (:func:`t2r_plugin.io.kitti.format_label_line`)."""
    return format_label_lines(annotation_to_objects(anno), with_score=with_score)


def round_trip(anno: Annotation, with_score: bool = True) -> Annotation:
    """Return the annotation as it reads back after :func:`write_annotation`."""
    return annotation_from_objects(
        parse_label_lines(annotation_lines(anno, with_score), '<round trip>')
    )


def annotation_from_instances(instances: Sequence[dict], source: str) -> Annotation:
    """Build a ground-truth annotation from info-file instances (see docs/info_format.md).

    Args:
        instances: ``info['instances']``; each needs ``name``, ``bbox``, ``bbox_3d``
            (camera ``x, y, z, l, h, w, ry``), ``truncated``, ``occluded`` and ``alpha``.
        source: Names the info file and sample in error messages.

    Returns:
        The annotation, in the order of ``instances``.
    """
    objects = []
    for k, inst in enumerate(instances):
        try:
            box3d = [float(v) for v in inst['bbox_3d']]
            bbox = [float(v) for v in inst['bbox']]
            truncated, occluded = float(inst['truncated']), float(inst['occluded'])
            alpha, name = float(inst['alpha']), str(inst['name'])
            score = float(inst.get('score', 0.0) or 0.0)
        except (KeyError, TypeError, ValueError) as err:
            raise InvalidInputError(
                f'{source}: instance {k} lacks a valid field for evaluation ({err!r}); '
                f'needs name, bbox, bbox_3d, truncated, occluded, alpha'
            ) from None
        if len(box3d) != 7 or len(bbox) != 4:
            raise InvalidInputError(
                f'{source}: instance {k} has bbox_3d of length {len(box3d)} (expected 7) '
                f'or bbox of length {len(bbox)} (expected 4)'
            )
        x, y, z, length, height, width, ry = box3d
        obj = KittiObject(
            name, truncated, occluded, alpha, bbox, [height, width, length], [x, y, z], ry, score
        )
        check_label_values(obj, f'{source}: instance {k} ({name})')
        obj.occluded = int(occluded)
        objects.append(obj)
    return annotation_from_objects(objects)


def predictions_to_annotation(
    bboxes_3d,
    scores,
    labels,
    class_names: Sequence[str],
    lidar2cam: np.ndarray,
    cam2img: np.ndarray,
    image_size: Tuple[int, int],
    source: str = '<predictions>',
) -> Annotation:
    """Convert one sample's 3D detections to a KITTI annotation in the camera frame.

    Boxes are converted with :func:`t2r_plugin.io.geometry.sensor_to_camera_boxes` (the exact
    inverse of the datasets' camera -> sensor conversion; the yaw turns with the calibration's
    rotation, which mmdet3d's default ``convert_to`` ignores); the image box
    is the projection of the box with P2 (:func:`t2r_plugin.io.geometry.image_boxes`: near-plane
    clipping, clipped to the image). Boxes whose projection misses the image entirely are
    dropped (mmdet3d's KITTI rule), and so are boxes with a size that is 0 at the written
    precision (counted in a :class:`EvaluationWarning`); alpha is ``ry - atan2(x, z)``.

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
    from mmdet3d.structures import (
        BaseInstance3DBoxes,
        Box3DMode,
        CameraInstance3DBoxes,
        LiDARInstance3DBoxes,
    )

    if not isinstance(bboxes_3d, BaseInstance3DBoxes):
        raise InvalidInputError(
            f'{source}: bboxes_3d must be mmdet3d 3D boxes '
            f'(BaseInstance3DBoxes), got {type(bboxes_3d).__name__}'
        )
    scores = np.asarray(
        scores.detach().cpu() if torch.is_tensor(scores) else scores, dtype=np.float64
    ).reshape(-1)
    labels = np.asarray(
        labels.detach().cpu() if torch.is_tensor(labels) else labels, dtype=np.int64
    ).reshape(-1)
    n = len(bboxes_3d)
    if len(scores) != n or len(labels) != n:
        raise InvalidInputError(
            f'{source}: {n} boxes but {len(scores)} scores and {len(labels)} labels'
        )
    if n == 0:
        return empty_annotation()
    if ((labels < 0) | (labels >= len(class_names))).any():
        raise InvalidInputError(
            f'{source}: predicted labels {sorted(set(labels.tolist()))} out of range for '
            f'classes {list(class_names)}'
        )
    if isinstance(bboxes_3d, CameraInstance3DBoxes):
        tensor = bboxes_3d.tensor[:, :7].detach().cpu().double().numpy()
    else:
        if not isinstance(bboxes_3d, LiDARInstance3DBoxes):  # depth boxes: an axis swap about z
            bboxes_3d = bboxes_3d.convert_to(Box3DMode.LIDAR)
        tensor = bboxes_3d.tensor[:, :7].detach().cpu().double().numpy()
        try:  # the inverse of the datasets' conversion: the yaw turns with the calibration
            tensor = sensor_to_camera_boxes(tensor, lidar2cam)
        except ValueError as err:
            raise InvalidInputError(f'{source}: {err}') from None
    if not (np.isfinite(tensor).all() and np.isfinite(scores).all()):
        raise InvalidInputError(f'{source}: predicted boxes or scores contain NaN/inf')
    # A box whose size is 0 at the written precision cannot be a KITTI line (the reader
    # refuses it): such degenerate outputs (untrained models) are dropped and counted.
    degenerate = (np.round(tensor[:, 3:6], GEOMETRY_DECIMALS) <= 0).any(axis=1)
    if degenerate.any():
        warnings.warn(
            f'{source}: dropped {int(degenerate.sum())} of {n} predicted boxes with a '
            f'size that is not > 0 at {GEOMETRY_DECIMALS} decimals',
            EvaluationWarning,
            stacklevel=2,
        )
    corners = camera_box_corners(tensor[:, :3], tensor[:, 3:6], tensor[:, 6])
    bbox, valid = image_boxes(corners, cam2img, image_size)
    keep = valid & ~degenerate
    tensor, bbox, scores, labels = tensor[keep], bbox[keep], scores[keep], labels[keep]
    loc, dims = tensor[:, :3], tensor[:, 3:6]
    ry = wrap_angle(tensor[:, 6])
    alpha = observation_angle(ry, loc[:, 0], loc[:, 2])
    m = len(scores)
    if m == 0:
        return empty_annotation()
    return dict(
        name=np.array([class_names[k] for k in labels]),
        truncated=np.zeros(m),
        occluded=np.zeros(m, np.int64),
        alpha=alpha,
        bbox=bbox,
        dimensions=dims,
        location=loc,
        rotation_y=ry,
        score=scores,
    )
