"""What the pictures draw of ground-truth and predicted boxes, shared by the BEV and camera views.

A :class:`BoxLayer` is one colour of boxes (ground truth, other objects or predictions) with
the text of each box; predictions are sorted by score and only the ``label_top_k`` best carry a
text, so that a picture of an untrained model with dozens of overlapping boxes stays readable
(ground truth is labelled apart: every box). Texts are put where they overlap no other text and
stay inside the view by :func:`place_labels`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, List, Optional, Sequence

import numpy as np
import torch
from matplotlib.transforms import Bbox, offset_copy
from mmdet3d.structures import LiDARInstance3DBoxes

if TYPE_CHECKING:
    from t2r_plugin.visualization.content import Scene

GT_COLOUR = '#1a9641'
PRED_COLOUR = '#d7191c'
#: Other objects of the frame (not the picture's ground truth).
OTHER_COLOUR = '#7f7f7f'
#: Predictions with a text (the best by score); the others are drawn without one.
DEFAULT_LABEL_TOP_K = 5
#: Vertical offsets (points) tried in turn for a text that would overlap one already placed.
LABEL_OFFSETS = (0, 9, -9, 18, -18, 27, -27, 36, -36, 45, -45)


@dataclass
class BoxLayer:
    """Boxes of one kind as the views draw them.

    Attributes:
        boxes: (N, 7) boxes in the point-sensor frame (bottom centre x, y, z, l, w, h, yaw).
        colour: Matplotlib colour.
        linestyle: ``'-'`` (ground truth), ``':'`` (other objects) or ``'--'`` (predictions).
        texts: (N,) text of each box, ``''`` for none.
        name: Legend name (``'ground truth'``, ``'other objects'``, ``'prediction'``).
        hidden_texts: How many boxes were left without a text (beyond the top k).
        note: What the legend adds after the count (the score threshold of predictions).
    """

    boxes: LiDARInstance3DBoxes
    colour: str
    linestyle: str
    texts: List[str]
    name: str
    hidden_texts: int = 0
    note: str = ''

    @property
    def legend(self) -> str:
        """The legend entry: the name, how many boxes are drawn and the note."""
        return f'{self.name} ({len(self.boxes)}{", " + self.note if self.note else ""})'


def as_boxes(boxes) -> Optional[LiDARInstance3DBoxes]:
    """``LiDARInstance3DBoxes`` of (N, 7) boxes (arrays, lists or boxes); None stays None."""
    if boxes is None:
        return None
    if isinstance(boxes, LiDARInstance3DBoxes):
        return boxes
    tensor = torch.as_tensor(np.asarray(boxes, dtype=np.float32)).reshape(-1, 7)
    return LiDARInstance3DBoxes(tensor)


def class_name(label, class_names: Sequence[str]) -> str:
    """Name of a class index (the index itself when outside ``class_names``)."""
    label = int(label)
    return class_names[label] if 0 <= label < len(class_names) else str(label)


def box_layers(
    scene: 'Scene', score_thr: float = 0.0, label_top_k: int = DEFAULT_LABEL_TOP_K
) -> List[BoxLayer]:
    """The box layers of a picture: those the scene holds, ground truth first.

    Args:
        scene: What to draw (:class:`~t2r_plugin.visualization.content.Scene`).
        score_thr: Predictions below it are left out.
        label_top_k: Texts for at most this many predictions (the best by score). Ground
            truth is labelled apart from it: every ground-truth box has its class name.

    Returns:
        One layer per kind of boxes the scene holds (``None`` kinds are not drawn; an empty
        one is a layer of no boxes, so that the legend says "0"): ground truth, other objects,
        predictions (sorted by decreasing score).
    """
    names = scene.class_names
    layers = []
    if scene.gt_boxes is not None:
        gt = scene.gt_boxes
        labels = scene.gt_labels
        texts = [class_name(v, names) for v in labels] if labels is not None else [''] * len(gt)
        layers.append(BoxLayer(gt, GT_COLOUR, '-', texts, 'ground truth'))
    if scene.other_boxes is not None:
        name = 'other objects' if scene.gt_boxes is not None else 'objects of the frame'
        other = scene.other_boxes
        layers.append(BoxLayer(other, OTHER_COLOUR, ':', [''] * len(other), name))
    pred = scene.pred_boxes
    if pred is not None:
        scores = np.ones(len(pred)) if scene.pred_scores is None else scene.pred_scores
        order = [i for i in np.argsort(-scores, kind='stable') if scores[i] >= score_thr]
        labels = scene.pred_labels
        texts = [
            (f'{class_name(labels[i], names)} ' if labels is not None else '') + f'{scores[i]:.2f}'
            if rank < label_top_k
            else ''
            for rank, i in enumerate(order)
        ]
        kept = pred[torch.as_tensor(np.asarray(order, dtype=np.int64))]
        hidden = max(0, len(order) - label_top_k)
        note = f'score >= {score_thr:g}' if score_thr > 0 else ''
        layers.append(BoxLayer(kept, PRED_COLOUR, '--', texts, 'prediction', hidden, note))
    return layers


def place_labels(ax, anchors: np.ndarray, texts: Sequence[str], colour: str, below: bool) -> list:
    """Write ``texts`` at ``anchors`` (data coordinates), moved up or down until none overlaps.

    A text that would reach past the edge of the axes (a box near the border of the picture) is
    moved inwards until it fits, so that no text is cut. Call it after the axes got their final
    position and limits (``tight_layout``, ``apply_aspect``): the overlap test uses the texts'
    extents on the canvas.

    Args:
        ax: The axes.
        anchors: (N, 2) positions in data coordinates.
        texts: (N,) texts; ``''`` entries are skipped.
        colour: Text colour.
        below: Put texts below their anchor (ground truth) instead of above (predictions).

    Returns:
        The ``Text`` artists written.
    """
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    placed: List[Bbox] = [t.get_window_extent(renderer) for t in getattr(ax, '_t2r_labels', [])]
    written = []
    view = ax.get_window_extent(renderer)
    dots = fig.dpi / 72.0  # canvas pixels per point
    for (x, y), text in zip(np.asarray(anchors, dtype=float).reshape(-1, 2), texts):
        if not text or not np.isfinite([x, y]).all():
            continue
        artist = ax.text(
            x,
            y,
            text,
            color=colour,
            fontsize=7,
            ha='center',
            va='top' if below else 'bottom',
            clip_on=True,
            bbox=dict(boxstyle='round,pad=0.15', fc='white', ec='none', alpha=0.75),
        )
        for dy in LABEL_OFFSETS:
            shift_y = (-dy - 3 if below else dy + 3) * dots
            artist.set_transform(offset_copy(ax.transData, fig=fig, y=shift_y, units='dots'))
            extent = artist.get_window_extent(renderer)
            # inwards, by what sticks out past each edge of the view (a box at the border)
            shift_x = max(0.0, view.x0 - extent.x0) - max(0.0, extent.x1 - view.x1)
            shift_y += max(0.0, view.y0 - extent.y0) - max(0.0, extent.y1 - view.y1)
            transform = offset_copy(ax.transData, fig=fig, x=shift_x, y=shift_y, units='dots')
            artist.set_transform(transform)
            extent = artist.get_window_extent(renderer)
            if not any(extent.overlaps(other) for other in placed):
                break
        else:  # no free place nearby: leave this text out rather than pile it on another
            artist.remove()
            continue
        placed.append(extent)
        written.append(artist)
    ax._t2r_labels = list(getattr(ax, '_t2r_labels', [])) + written
    return written


@dataclass
class BoxPoints:
    """What the points say about each box.

    Attributes:
        ranges: (N,) distance of the box centre from the sensor in the ground plane (m).
        num_points: (N,) points inside the box.
        radial_speeds: (N,) median compensated radial velocity of those points (m/s; NaN
            without points or without a velocity column).
    """

    ranges: np.ndarray
    num_points: np.ndarray
    radial_speeds: np.ndarray


def box_points(
    points: np.ndarray, boxes: LiDARInstance3DBoxes, velocity_dim: Optional[int] = 5
) -> BoxPoints:
    """Range, point count and radial speed of sensor-frame boxes (mmcv's CPU points-in-boxes).

    Args:
        points: (P, C) sensor-frame points; column ``velocity_dim`` is the compensated radial
            velocity (m/s) where C > ``velocity_dim``.
        boxes: (N,) boxes in the same frame.
        velocity_dim: Velocity column (None: no speeds).
    """
    from mmcv.ops import points_in_boxes_cpu

    tensor = boxes.tensor[:, :7].float().cpu()
    ranges = torch.linalg.norm(boxes.gravity_center[:, :2].cpu(), dim=1).numpy()
    num = np.zeros(len(boxes), dtype=np.int64)
    speeds = np.full(len(boxes), np.nan)
    finite = torch.isfinite(tensor).all(1).numpy()
    if len(points) and finite.any():
        xyz = torch.as_tensor(np.ascontiguousarray(points[:, :3], dtype=np.float32))
        inside = points_in_boxes_cpu(xyz[None], tensor[finite][None])[0].numpy().astype(bool)
        for col, i in enumerate(np.nonzero(finite)[0]):
            mask = inside[:, col]
            num[i] = int(mask.sum())
            if num[i] and velocity_dim is not None and points.shape[1] > velocity_dim:
                speeds[i] = float(np.median(points[mask, velocity_dim]))
    return BoxPoints(ranges, num, speeds)
