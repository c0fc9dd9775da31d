"""What a picture draws: one :class:`Scene` (points, prompt, boxes, camera), one argument.

The pictures (:func:`~t2r_plugin.visualization.render_bev`,
:func:`~t2r_plugin.visualization.render_scene`, :func:`~t2r_plugin.visualization.scene_figure`)
and their box layers take a :class:`Scene`; how they draw it (extent, colours, thresholds,
resolution) stays in their keyword arguments. Something new to draw is a field here and its
drawing code, not a new argument of every function: the second cloud of a multi-sensor frame
(``lidar_points``) is one.

Three kinds of boxes, each drawn only when the scene holds it (``None``: not drawn, not in the
legend):

* ``gt_*``: the ground truth of the picture: a prompt's referents on Talk2Radar, every object
  on VoD;
* ``pred_*``: the model's boxes;
* ``other_*``: other objects of the frame (e.g. those of a label file that no prompt is known
  to refer to), drawn apart so that they never read as a prompt's referents.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Union

import numpy as np

from t2r_plugin.visualization.boxes import as_boxes

__all__ = ['Scene', 'as_scene', 'DEFAULT_CLASSES']

DEFAULT_CLASSES = ('Pedestrian', 'Cyclist', 'Car')
#: The per-box values of each kind of boxes (``<kind>_<value>`` fields).
_BOX_VALUES = dict(gt=('labels',), pred=('scores', 'labels'), other=('labels',))


@dataclass
class Scene:
    """One picture's content.

    Attributes:
        points: (N, C >= 3) points in the sensor frame (x forward, y left, z up; m); radar
            points have the compensated radial velocity (m/s) in column 5.
        prompt: The prompt (the title); ``None`` or ``''``: no prompt.
        gt_boxes: (M, 7) sensor-frame boxes (bottom centre x, y, z, l, w, h in m, yaw in rad)
            or ``LiDARInstance3DBoxes``; None: no ground truth drawn.
        gt_labels: (M,) class indices of ``gt_boxes``.
        pred_boxes: (K, 7) predicted boxes, as ``gt_boxes``.
        pred_scores: (K,) their scores (all 1 when None).
        pred_labels: (K,) their class indices.
        other_boxes: (J, 7) other objects of the frame, as ``gt_boxes``.
        other_labels: (J,) their class indices.
        class_names: Names of the class indices.
        image: The frame's camera image (a file or (H, W, 3) uint8 RGB); None: the BEV alone.
        lidar2cam: (4, 4) sensor -> rectified camera (``R0_rect @ Tr_velo_to_cam``), needed
            with ``image``.
        cam2img: (4, 4) or (3, 4) P2, needed with ``image``.
        lidar_points: (L, C >= 3) a second cloud, LiDAR, in the same frame as ``points``
            (a multi-sensor frame: ``points`` are then its radar's); drawn small in one
            neutral colour under ``points``, apart from their colour scale. None: not drawn.

    Raises:
        ValueError: Points that are not (N, C >= 3), labels or scores whose number differs
            from their boxes', an image without both matrices.
    """

    points: np.ndarray
    prompt: Optional[str] = ''
    gt_boxes: Any = None
    gt_labels: Optional[Sequence[int]] = None
    pred_boxes: Any = None
    pred_scores: Optional[Sequence[float]] = None
    pred_labels: Optional[Sequence[int]] = None
    other_boxes: Any = None
    other_labels: Optional[Sequence[int]] = None
    class_names: Sequence[str] = field(default=DEFAULT_CLASSES)
    image: Union[None, str, os.PathLike, np.ndarray] = None
    lidar2cam: Optional[np.ndarray] = None
    cam2img: Optional[np.ndarray] = None
    lidar_points: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float32)
        if self.points.ndim != 2 or self.points.shape[1] < 3:
            raise ValueError(f'a picture needs (N, C >= 3) points, got shape {self.points.shape}')
        if self.lidar_points is not None:
            self.lidar_points = np.asarray(self.lidar_points, dtype=np.float32)
            if self.lidar_points.ndim != 2 or self.lidar_points.shape[1] < 3:
                raise ValueError(
                    f'lidar_points must be (L, C >= 3), got shape {self.lidar_points.shape}'
                )
        self.prompt = self.prompt or ''
        self.class_names = tuple(self.class_names)
        for kind, values in _BOX_VALUES.items():
            boxes = as_boxes(getattr(self, f'{kind}_boxes'))
            setattr(self, f'{kind}_boxes', boxes)
            for value in values:
                name = f'{kind}_{value}'
                array = getattr(self, name)
                if array is None:
                    continue
                array = np.asarray(array, dtype=float if value == 'scores' else np.int64)
                array = array.reshape(-1)
                if boxes is None or len(array) != len(boxes):
                    raise ValueError(
                        f'{name}: {len(array)} values for '
                        f'{0 if boxes is None else len(boxes)} {kind}_boxes'
                    )
                setattr(self, name, array)
        if self.image is not None and (self.lidar2cam is None or self.cam2img is None):
            raise ValueError(
                'a camera view needs the calibration (lidar2cam and cam2img) with the image'
            )
        if self.lidar2cam is not None:
            self.lidar2cam = np.asarray(self.lidar2cam, dtype=np.float64)
        if self.cam2img is not None:
            self.cam2img = np.asarray(self.cam2img, dtype=np.float64)

    @classmethod
    def from_data_sample(
        cls,
        points: np.ndarray,
        data_sample,
        class_names: Sequence[str] = DEFAULT_CLASSES,
        draw_gt: bool = True,
        draw_pred: bool = True,
        image: Union[None, str, os.PathLike, np.ndarray] = None,
        lidar_points: Optional[np.ndarray] = None,
    ) -> 'Scene':
        """The scene of an mmdet3d ``Det3DDataSample`` (what ``add_datasample`` is given).

        Ground truth comes from ``gt_instances_3d``, else (test pipelines pack no labels) from
        ``eval_ann_info``; predictions from ``pred_instances_3d``; the prompt, ``lidar2cam``
        and ``cam2img`` from the metainfo. ``image`` (the sample's ``img_path``, checked by
        the caller) gives the camera view when the metainfo has both matrices;
        ``lidar_points`` is the second cloud of a multi-sensor sample.
        """
        gt_boxes = gt_labels = pred_boxes = pred_scores = pred_labels = None
        if draw_gt:
            if 'gt_instances_3d' in data_sample and len(data_sample.gt_instances_3d):
                gt_boxes = data_sample.gt_instances_3d.bboxes_3d
                gt_labels = data_sample.gt_instances_3d.labels_3d.cpu().numpy()
            elif 'eval_ann_info' in data_sample and data_sample.eval_ann_info:
                ann = data_sample.eval_ann_info
                gt_boxes, gt_labels = ann['gt_bboxes_3d'], np.asarray(ann['gt_labels_3d'])
            else:  # asked for, none there: an empty layer (the legend says 0)
                gt_boxes, gt_labels = np.zeros((0, 7), np.float32), []
        if draw_pred and 'pred_instances_3d' in data_sample:
            pred = data_sample.pred_instances_3d
            pred_boxes = pred.bboxes_3d
            pred_scores = pred.scores_3d.cpu().numpy()
            pred_labels = pred.labels_3d.cpu().numpy()
        meta = data_sample.metainfo
        with_camera = image is not None and 'lidar2cam' in meta and 'cam2img' in meta
        return cls(
            points,
            prompt=meta.get('prompt', ''),
            gt_boxes=gt_boxes,
            gt_labels=gt_labels,
            pred_boxes=pred_boxes,
            pred_scores=pred_scores,
            pred_labels=pred_labels,
            class_names=class_names,
            image=image if with_camera else None,
            lidar2cam=meta['lidar2cam'] if with_camera else None,
            cam2img=meta['cam2img'] if with_camera else None,
            lidar_points=lidar_points,
        )


def as_scene(scene: Union[Scene, np.ndarray], prompt: Optional[str] = None, **fields) -> Scene:
    """``scene`` itself, or a :class:`Scene` of points and fields given one by one.

    The pictures accept both ``render_scene(Scene(points, prompt, gt_boxes=...))`` and the
    shorthand ``render_scene(points, prompt, gt_boxes=...)``; the fields are
    :class:`Scene`'s.
    """
    if isinstance(scene, Scene):
        if prompt is not None or fields:
            raise TypeError('give a Scene or its fields, not both')
        return scene
    return Scene(scene, '' if prompt is None else prompt, **fields)
