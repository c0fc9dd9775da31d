"""What ``t2r infer`` changes in a config and adds to its results, besides running the model.

* :func:`parse_cfg_options`: ``--cfg-options KEY=VALUE ...`` read as mmdet3d's tools read them;
* :func:`lower_score_thresholds`: a requested score threshold below the model's own reaches the
  model (its heads drop low-score boxes before the inferencer sees them);
* :func:`ground_truth_boxes`: the boxes of a KITTI label file in the point-sensor frame, to draw
  as ground truth.
"""

from __future__ import annotations

import os
from typing import Dict, List, Sequence, Tuple, Union

import numpy as np

#: Keys of the score thresholds in mmdet3d heads' configs: ``test_cfg.score_thr`` (anchor
#: heads), ``test_cfg.pts.score_threshold`` and ``bbox_coder.score_threshold`` (CenterPoint).
SCORE_THRESHOLD_KEYS = ('score_thr', 'score_threshold')


def parse_cfg_options(pairs: Sequence[str]) -> dict:
    """``KEY=VALUE`` strings as mmengine's ``DictAction`` (the tools' ``--cfg-options``) reads them.

    Values are ints, floats, booleans, None, or lists / tuples of them (``a=[1,2]``,
    ``b=(0.1,0.2)``, ``c=1,2``); anything else stays a string.

    Raises:
        ValueError: A pair without ``=`` or with an empty key.
    """
    from mmengine.config import DictAction

    options = {}
    for pair in pairs:
        key, sep, value = pair.partition('=')
        if not sep or not key:
            raise ValueError(f'--cfg-options {pair!r}: expected KEY=VALUE, e.g. data_root=DIR')
        options[key] = DictAction._parse_iterable(value)
    return options


def lower_score_thresholds(model_cfg: dict, score_thr: float) -> Dict[str, float]:
    """Lower every score threshold of a model config that is above ``score_thr`` to it.

    Args:
        model_cfg: The ``model`` config (changed in place).
        score_thr: The threshold wanted, in [0, 1].

    Returns:
        ``{dotted key: the old value}`` of every threshold lowered.
    """
    lowered: Dict[str, float] = {}

    def walk(node, path: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                where = f'{path}.{key}' if path else key
                if key in SCORE_THRESHOLD_KEYS and isinstance(value, (int, float)):
                    if value > score_thr:
                        lowered[where] = value
                        node[key] = score_thr
                else:
                    walk(value, where)
        elif isinstance(node, (list, tuple)):
            for i, value in enumerate(node):
                walk(value, f'{path}[{i}]')

    walk(model_cfg, 'model')
    return lowered


def ground_truth_boxes(
    label_file: Union[str, os.PathLike],
    calib: Union[str, os.PathLike, dict],
    class_names: Sequence[str],
) -> Tuple[List[List[float]], List[int], int]:
    """The objects of a KITTI label file as boxes in the point-sensor frame.

    Args:
        label_file: The frame's ``label_2`` file (camera frame, 15 columns; a 16th score
            column is read too).
        calib: The frame's KITTI calibration (file or ``read_calib`` dict).
        class_names: The model's classes; objects of other classes (and DontCare regions)
            are left out.

    Returns:
        ``(boxes, labels, left_out)``: (M, 7) boxes x, y, z (bottom centre), l, w, h (m), yaw
        (rad) in the sensor frame, their class indices, and how many objects were left out.
    """
    from t2r_plugin.errors import InvalidInputError
    from t2r_plugin.io.geometry import camera_to_sensor_boxes
    from t2r_plugin.io.kitti import calib_to_matrices, read_calib, read_label_file
    from t2r_plugin.io.vod_release import check_class_name

    objects = read_label_file(label_file)
    for obj in objects:  # as create-data: a typo or a foreign label set is not left out silently
        check_class_name(obj.name, str(label_file))
    raw = read_calib(calib) if isinstance(calib, (str, os.PathLike)) else calib
    lidar2cam = calib_to_matrices(raw)['lidar2cam']
    kept = [o for o in objects if o.name in class_names]
    camera = np.array([o.bbox_3d for o in kept], dtype=np.float32).reshape(-1, 7)
    # the dataset's conversion (Talk2RadarDataset.parse_ann_info): camera -> point sensor
    try:
        boxes = camera_to_sensor_boxes(camera, lidar2cam).astype(np.float32)
    except ValueError as err:
        where = calib if isinstance(calib, (str, os.PathLike)) else f'calibration of {label_file}'
        raise InvalidInputError(f'{where}: {err}') from None
    labels = [list(class_names).index(o.name) for o in kept]
    return boxes.tolist(), labels, len(objects) - len(kept)
