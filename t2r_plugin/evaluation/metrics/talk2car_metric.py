"""``Talk2CarMetric``: BEV and 3D AP_A / AP_B of the referred objects (MSSG's table).

The protocol (matching, AP, IoU thresholds) is
:mod:`t2r_plugin.evaluation.functional.talk2car_eval`; docs/evaluation.md ("Talk2Car").
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence

import numpy as np
from mmdet3d.registry import METRICS
from mmengine.logging import print_log

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.evaluation.functional.talk2car_eval import (
    DEFAULT_IOU_THRESHOLDS,
    KINDS,
    average_precision,
    box_ious,
    check_iou_thresholds,
    iou_group,
    match_commands,
    recall_grid,
    referent_boxes,
    top1_hits,
)
from t2r_plugin.evaluation.metrics.base import InfoFileMetric, sample_field


@METRICS.register_module()
class Talk2CarMetric(InfoFileMetric):
    """BEV and 3D AP_A / AP_B (and top-1 accuracy) of Talk2Car commands.

    Result keys (percent, Python floats; prefix ``Talk2Car/``): ``BEV_AP_A``, ``BEV_AP_B``,
    ``3D_AP_A``, ``3D_AP_B``, the top-1 accuracies ``BEV_Acc_A`` ... (the best-scored box of a
    command hits its referent), and ``num_commands``.

    Args:
        ann_file: The split's info file (``t2r create-data --dataset talk2car``); None (the
            default) evaluates the info file of the dataset evaluated, which mmengine's loops
            pass on in ``dataset_meta`` (``Talk2CarDataset`` puts its ``ann_file`` there).
        iou_thresholds: ``{setting: {'vehicle': IoU, 'other': IoU}}``; default
            :data:`DEFAULT_IOU_THRESHOLDS` (settings ``A`` and ``B``).
        recall_points: 40 (KITTI R40, default) or 11.
        collect_device: See :class:`mmengine.evaluator.BaseMetric`.
        prefix: Key prefix (``Talk2Car`` when None).
        backend_args: File backend arguments for loading ``ann_file``.
    """

    default_prefix = 'Talk2Car'
    DATASET = 'Talk2Car'

    def __init__(
        self,
        ann_file: Optional[str] = None,
        iou_thresholds: Optional[Dict[str, Dict[str, float]]] = None,
        recall_points: int = 40,
        collect_device: str = 'cpu',
        prefix: Optional[str] = None,
        backend_args: Optional[dict] = None,
    ) -> None:
        super().__init__(
            ann_file, collect_device=collect_device, prefix=prefix, backend_args=backend_args
        )
        self.iou_thresholds = check_iou_thresholds(
            DEFAULT_IOU_THRESHOLDS if iou_thresholds is None else iou_thresholds
        )
        recall_grid(recall_points)
        self.recall_points = recall_points

    def process(self, data_batch: dict, data_samples: Sequence) -> None:
        """Keep each command's predicted boxes (first 7 numbers) and scores."""
        for sample in data_samples:
            pred = sample_field(sample, 'pred_instances_3d')
            boxes = sample_field(pred, 'bboxes_3d')
            tensor = getattr(boxes, 'tensor', boxes)
            self.results.append(
                dict(
                    sample_idx=int(sample_field(sample, 'sample_idx')),
                    boxes=np.asarray(tensor.detach().cpu().numpy()[:, :7], dtype=np.float64),
                    scores=np.asarray(sample_field(pred, 'scores_3d').detach().cpu().numpy()),
                )
            )

    def compute_metrics(self, results: List[dict]) -> Dict[str, float]:
        """AP_A / AP_B and top-1 accuracies over the processed commands (percent)."""
        self.infos  # noqa: B018  (loads and checks the info file, also with no results)
        scores, ious, groups = [], {k: [] for k in KINDS}, []
        for res in results:
            info = self._info(res['sample_idx'])
            gt, cats = referent_boxes(info)
            bev, iou3d = box_ious(res['boxes'], gt)
            scores.append(res['scores'])
            ious['BEV'].append(bev)
            ious['3D'].append(iou3d)
            groups.append([iou_group(c) for c in cats])
        if not any(groups):
            raise InvalidInputError(
                f'{self.ann_file}: none of the {len(results)} evaluated commands has a referred '
                f'object (test commands carry none): nothing to score'
            )
        metrics: Dict[str, float] = {}
        for name, per_group in self.iou_thresholds.items():
            thr = [np.array([per_group[g] for g in gs], dtype=np.float64) for gs in groups]
            for kind in KINDS:
                s, tp, num_gt = match_commands(scores, ious[kind], thr)
                ap = average_precision(s, tp, num_gt, self.recall_points)
                hits, total = top1_hits(scores, ious[kind], thr)
                metrics[f'{kind}_AP_{name}'] = round(100.0 * ap, 4)
                metrics[f'{kind}_Acc_{name}'] = round(100.0 * hits / total, 4)
        metrics['num_commands'] = float(sum(bool(g) for g in groups))
        print_log(self._table(metrics), logger='current')
        return metrics

    def _table(self, metrics: Dict[str, float]) -> str:
        cols = [f'{k}_AP_{n}' for k in KINDS for n in self.iou_thresholds]
        thr = ', '.join(
            f'{n}: vehicle {g["vehicle"]:g} / other {g["other"]:g}'
            for n, g in self.iou_thresholds.items()
        )
        return (
            f'Talk2Car grounding ({int(metrics["num_commands"])} commands, R{self.recall_points}, '
            f'IoU {thr})\n'
            + '  '.join(f'{c:>9}' for c in cols)
            + '\n'
            + '  '.join(f'{metrics[c]:>9.2f}' for c in cols)
        )
