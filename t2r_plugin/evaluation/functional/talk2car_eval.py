"""Talk2Car grounding evaluation: BEV and 3D AP_A / AP_B of the referred objects (MSSG's table).

Each evaluated sample is one command; its ground truth is the referred object (in the LiDAR
frame, from the info file), its predictions the boxes and scores the model returns for the
command. Matching is class-agnostic: grounding asks *which* object, and a box on the referent
counts whatever class the head gave it. Per command, predictions are taken by descending score
and each is a true positive when it overlaps a not yet matched referent by at least that
referent's IoU threshold, else a false positive; AP is then computed over all commands
together from the precision / recall curve (``recall_points`` interpolation, KITTI's R40 by
default), and every referent counts, including those of classes the detector does not have.

AP_A and AP_B differ in their IoU thresholds (the Talk2Radar paper, Talk2Car table, after
MSSG, Cheng et al. 2023). The thresholds per referent group are configurable; what the defaults
are and where they come from is in docs/evaluation.md ("Talk2Car").

The IoUs are mmdet3d's: ``LiDARInstance3DBoxes.overlaps`` (3D) and mmcv's
``box_iou_rotated`` on the boxes' BEV rectangles, as ``overlaps`` computes it. The mmengine
metric on these functions is :class:`~t2r_plugin.evaluation.metrics.Talk2CarMetric`.
"""

from __future__ import annotations

from typing import Dict, List, Sequence, Tuple

import numpy as np

#: IoU thresholds of AP_A and AP_B per referent group (see :func:`iou_group`).
DEFAULT_IOU_THRESHOLDS: Dict[str, Dict[str, float]] = dict(
    A=dict(vehicle=0.5, other=0.25),
    B=dict(vehicle=0.7, other=0.5),
)
#: Two-wheelers are grouped with pedestrians (KITTI's Cyclist thresholds), not with cars.
_SMALL_VEHICLES = ('vehicle.bicycle', 'vehicle.motorcycle')
RECALL_POINTS = (11, 40)
KINDS = ('BEV', '3D')


def iou_group(category: str) -> str:
    """The IoU group of a nuScenes category: ``'vehicle'`` or ``'other'``.

    ``vehicle``: cars, trucks, buses, trailers, construction and emergency vehicles (nuScenes
    ``vehicle.*`` except bicycles and motorcycles); ``other``: everything else.
    """
    if category.startswith('vehicle.') and category not in _SMALL_VEHICLES:
        return 'vehicle'
    return 'other'


def check_iou_thresholds(thresholds: Dict[str, Dict[str, float]]) -> Dict[str, Dict[str, float]]:
    """Validate ``{setting: {group: IoU}}`` (IoUs in (0, 1], groups ``vehicle`` and ``other``)."""
    if not isinstance(thresholds, dict) or not thresholds:
        raise ValueError(f'iou_thresholds must be a non-empty dict, got {thresholds!r}')
    out = {}
    for name, groups in thresholds.items():
        if not isinstance(groups, dict) or set(groups) != {'vehicle', 'other'}:
            raise ValueError(
                f'iou_thresholds[{name!r}] must give the groups "vehicle" and "other", got '
                f'{groups!r}'
            )
        for group, thr in groups.items():
            if not isinstance(thr, (int, float)) or not 0 < thr <= 1:
                raise ValueError(f'iou_thresholds[{name!r}][{group!r}] must be in (0, 1]')
        out[str(name)] = {g: float(t) for g, t in groups.items()}
    return out


def recall_grid(recall_points: int) -> np.ndarray:
    """The recall levels AP averages over: KITTI's R40 (1/40 ... 1) or R11 (0, 0.1, ... 1).

    Raises:
        ValueError: ``recall_points`` is neither 40 nor 11.
    """
    if recall_points == 40:
        return np.arange(1, 41) / 40.0  # KITTI R40: recall 0 left out
    if recall_points == 11:
        return np.linspace(0.0, 1.0, 11)
    raise ValueError(f'recall_points must be one of {RECALL_POINTS}, got {recall_points}')


def match_commands(
    scores: Sequence[np.ndarray], ious: Sequence[np.ndarray], thresholds: Sequence[np.ndarray]
) -> Tuple[np.ndarray, np.ndarray, int]:
    """Greedy matching of every command's predictions to its referents.

    Args:
        scores: Per command, (P,) prediction scores.
        ious: Per command, (P, G) IoU of each prediction with each referent.
        thresholds: Per command, (G,) IoU threshold of each referent.

    Returns:
        All predictions' scores (sum P,), whether each is a true positive, and the number of
        referents (sum G).
    """
    all_scores, all_tp, num_gt = [], [], 0
    for s, iou, thr in zip(scores, ious, thresholds):
        s = np.asarray(s, dtype=np.float64).reshape(-1)
        num_gt += len(thr)
        tp = np.zeros(len(s), dtype=bool)
        free = np.ones(len(thr), dtype=bool)
        for p in np.argsort(-s, kind='stable'):
            if not free.any():
                break
            ok = free & (iou[p] >= thr)
            if ok.any():
                g = int(np.argmax(np.where(ok, iou[p], -1.0)))
                free[g] = False
                tp[p] = True
        all_scores.append(s)
        all_tp.append(tp)
    if not all_scores:
        return np.zeros(0), np.zeros(0, dtype=bool), num_gt
    return np.concatenate(all_scores), np.concatenate(all_tp), num_gt


def average_precision(
    scores: np.ndarray, tp: np.ndarray, num_gt: int, recall_points: int = 40
) -> float:
    """Interpolated AP in [0, 1] of scored detections (max precision at recall >= r).

    The precision / recall curve has one point per distinct score (the detections scored at
    least that much), as a score-threshold sweep gives it.

    Args:
        scores: (N,) scores of all predictions.
        tp: (N,) bool, true positives.
        num_gt: Number of ground-truth objects (> 0).
        recall_points: 40 (KITTI R40: r = 1/40 ... 1) or 11 (r = 0, 0.1, ... 1).
    """
    if num_gt <= 0:
        raise ValueError('average_precision needs at least one ground-truth object')
    grid = recall_grid(recall_points)
    order = np.argsort(-scores, kind='stable')
    hits = np.cumsum(tp[order])
    counts = np.arange(1, len(order) + 1)
    # One point per distinct score (all detections at or above it), so that the order of
    # tied scores cannot change the curve.
    sorted_scores = scores[order]
    last_of_tie = np.append(sorted_scores[1:] != sorted_scores[:-1], True) if len(order) else []
    hits, counts = hits[last_of_tie], counts[last_of_tie]
    recall = hits / num_gt
    precision = hits / counts
    # precision envelope: the best precision at this recall or any higher one
    envelope = np.maximum.accumulate(precision[::-1])[::-1] if len(precision) else precision
    ap = 0.0
    for r in grid:
        reached = np.nonzero(recall >= r - 1e-12)[0]
        ap += float(envelope[reached[0]]) if len(reached) else 0.0
    return ap / len(grid)


def top1_hits(
    scores: Sequence[np.ndarray], ious: Sequence[np.ndarray], thresholds: Sequence[np.ndarray]
) -> Tuple[int, int]:
    """Commands whose best-scored box overlaps a referent enough, and commands with referents."""
    hits = total = 0
    for s, iou, thr in zip(scores, ious, thresholds):
        if not len(thr):
            continue
        total += 1
        if len(s):
            best = int(np.argmax(s))
            hits += bool((iou[best] >= thr).any())
    return hits, total


def box_ious(pred: np.ndarray, gt: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """BEV and 3D IoU of LiDAR boxes (x, y, z of the bottom centre, l, w, h, yaw).

    Args:
        pred: (P, 7) boxes.
        gt: (G, 7) boxes.

    Returns:
        ``(bev, iou3d)``, each (P, G).
    """
    import torch
    from mmcv.ops import box_iou_rotated
    from mmdet3d.structures import LiDARInstance3DBoxes

    if len(pred) == 0 or len(gt) == 0:
        empty = np.zeros((len(pred), len(gt)))
        return empty, empty.copy()
    p = LiDARInstance3DBoxes(torch.as_tensor(pred, dtype=torch.float32))
    g = LiDARInstance3DBoxes(torch.as_tensor(gt, dtype=torch.float32))
    iou3d = LiDARInstance3DBoxes.overlaps(p, g).numpy()
    bev_p, bev_g = p.bev, g.bev
    bev_p[:, 2:4] = bev_p[:, 2:4].clamp(min=1e-4)  # as overlaps() guards box_iou_rotated
    bev_g[:, 2:4] = bev_g[:, 2:4].clamp(min=1e-4)
    bev = box_iou_rotated(bev_p, bev_g).numpy()
    return bev.astype(np.float64), iou3d.astype(np.float64)


def referent_boxes(info: dict) -> Tuple[np.ndarray, List[str]]:
    """The referents of an info entry as bottom-centre LiDAR boxes (G, 7) and categories."""
    boxes, cats = [], []
    for inst in info['instances']:
        x, y, z, length, w, h, yaw = (float(v) for v in inst['bbox_3d'][:7])
        boxes.append([x, y, z - h / 2, length, w, h, yaw])  # infos store the gravity centre
        cats.append(inst.get('category', inst.get('name', '')))
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 7), cats
