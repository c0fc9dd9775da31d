"""``Talk2RadarMetric``: the VoD protocol on Talk2Radar predictions, with the paper's breakdowns.

Each evaluated sample is one prompt of one frame (its ground truth are the objects the prompt
refers to), evaluated like a devkit frame by
:class:`~t2r_plugin.evaluation.metrics.base_vod_metric.BaseVoDMetric`; this class adds the
breakdowns by prompt type and by depth bin. Result keys: docs/evaluation.md.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from mmdet3d.registry import METRICS

from t2r_plugin.datasets.prompt_tags import TAGS, infer_prompt_tags, validate_tags
from t2r_plugin.evaluation.functional.vod_eval import (
    DEFAULT_DEVKIT,
    DEPTH_BINS,
    DRIVING_CORRIDOR,
    ENTIRE_AREA,
    EVAL_CLASSES,
    EvalArea,
    VoDEvaluator,
    depth_bin_area,
)
from t2r_plugin.evaluation.functional.vod_eval import METRICS as VOD_METRICS
from t2r_plugin.evaluation.metrics.base_vod_metric import BaseVoDMetric

BREAKDOWNS = ('prompt_type', 'depth')


@METRICS.register_module()
class Talk2RadarMetric(BaseVoDMetric):
    """VoD-exact 3D/BEV AP and AOS for both VoD areas, per prompt type and per depth bin.

    Args:
        ann_file: The split's info file (docs/info_format.md) whose ground truth, calibration
            and prompt tags are used; None: the evaluated dataset's (see ``BaseVoDMetric``).
        pred_label_dir: If set, write each sample's predictions there as a KITTI label file
            with the score column (e.g. for submission or for the official devkit).
        gt_label_dir: If set, write each sample's ground truth there (15 columns), so that
            ``t2r eval`` or the devkit can be run on the same frames, also with several
            prompts per frame.
        label_file_names: How written files are named: ``frame_id``, ``prompt_id``,
            ``sample_idx``, or ``auto`` (frame id when every evaluated frame has one prompt,
            else prompt id).
        breakdowns: Any of ``prompt_type`` (samples whose prompt has the tag motion / depth /
            velocity; the info's ``prompt_tags``, else the keyword rule of
            :func:`t2r_plugin.datasets.prompt_tags.infer_prompt_tags`) and ``depth`` (boxes
            whose camera depth lies in each of ``depth_bins``).
        breakdown_area: The area(s) the breakdowns are computed in: ``EAA``, ``DCA`` or both
            (the default, since the paper does not say which area its breakdown tables use).
        depth_bins: ``(z_min, z_max)`` pairs in metres, ``z_max=None`` for an open bin.
        metrics: Any of ``3d``, ``bev``, ``2d`` (image-box AP), ``aos``.
        format_only: Compute nothing: write each sample's predictions as a KITTI label file
            (16 columns, named by ``label_file_names``) into ``submission_dir``, e.g. for the
            test split, whose labels are not public (its infos need no instances). The folder
            is replaced as a whole once every file is written.
        submission_dir: Folder of the ``format_only`` label files (required with it).
        collect_device: See :class:`mmengine.evaluator.BaseMetric`.
        prefix: Key prefix, default ``Talk2Radar``.
        backend_args: File backend arguments for loading ``ann_file``.
        devkit: ``'repository'`` (default) or ``'pypi-1.0.3'`` (see ``BaseVoDMetric``).
    """

    default_prefix = 'Talk2Radar'
    #: VoD detection infos (one prompt-less sample per frame) belong to ``VoDMetric``.
    DATASET = 'Talk2Radar'

    def __init__(
        self,
        ann_file: Optional[str] = None,
        pred_label_dir: Optional[str] = None,
        gt_label_dir: Optional[str] = None,
        label_file_names: str = 'auto',
        breakdowns: Sequence[str] = BREAKDOWNS,
        breakdown_area: Union[str, Sequence[str]] = ('EAA', 'DCA'),
        depth_bins: Sequence[Tuple[float, Optional[float]]] = DEPTH_BINS,
        metrics: Sequence[str] = VOD_METRICS,
        format_only: bool = False,
        submission_dir: Optional[str] = None,
        collect_device: str = 'cpu',
        prefix: Optional[str] = None,
        backend_args: Optional[dict] = None,
        devkit: str = DEFAULT_DEVKIT,
    ) -> None:
        super().__init__(
            ann_file,
            pred_label_dir=pred_label_dir,
            gt_label_dir=gt_label_dir,
            label_file_names=label_file_names,
            metrics=metrics,
            format_only=format_only,
            submission_dir=submission_dir,
            collect_device=collect_device,
            prefix=prefix,
            backend_args=backend_args,
            devkit=devkit,
        )
        bad = [b for b in breakdowns if b not in BREAKDOWNS]
        if bad:
            raise ValueError(f'unknown breakdowns {bad}; choose from {BREAKDOWNS}')
        areas = {a.key: a for a in (ENTIRE_AREA, DRIVING_CORRIDOR)}
        chosen = (breakdown_area,) if isinstance(breakdown_area, str) else tuple(breakdown_area)
        if not chosen or any(a not in areas for a in chosen) or len(set(chosen)) != len(chosen):
            raise ValueError(
                f'breakdown_area must be EAA, DCA or both (a sequence), got {breakdown_area!r}'
            )
        self.breakdowns = tuple(breakdowns)
        self.breakdown_areas = tuple(areas[a] for a in chosen)
        self.depth_bins = tuple(
            (float(lo), None if hi is None else float(hi)) for lo, hi in depth_bins
        )

    def _tags(self, info: dict) -> List[str]:
        tags = info.get('prompt_tags')
        if tags is None:
            return infer_prompt_tags(str(info.get('prompt', '')))
        return validate_tags(tags, f'{self.ann_file} (sample_idx {info["sample_idx"]})')

    def _add_figures(
        self,
        evaluator: VoDEvaluator,
        infos: Sequence[dict],
        metrics: Dict[str, float],
        table: List[str],
    ) -> None:
        """The breakdowns by prompt type and by depth bin (3D AP, in each ``breakdown_area``)."""
        for base in self.breakdown_areas:
            self._add_area_figures(evaluator, infos, metrics, table, base)

    def _add_area_figures(
        self,
        evaluator: VoDEvaluator,
        infos: Sequence[dict],
        metrics: Dict[str, float],
        table: List[str],
        base: EvalArea,
    ) -> None:
        """The breakdowns of one area (keys ``<area>/prompt_<tag>/...``, ``<area>/depth_...``)."""
        if 'prompt_type' in self.breakdowns:
            tags = [set(self._tags(info)) for info in infos]
            for tag in TAGS:
                mask = np.array([tag in t for t in tags], dtype=bool)
                area = dataclasses.replace(
                    base, key=f'{base.key}/prompt_{tag}', title=f'{base.title}, {tag} prompts'
                )
                metrics[f'{area.key}/num_samples'] = int(mask.sum())
                if mask.any():
                    metrics.update(self._breakdown(evaluator, area, mask))
            table.append(
                self._breakdown_table(
                    [f'{base.key}/prompt_{t}' for t in TAGS], metrics, f'prompt type ({base.key})'
                )
            )
        if 'depth' in self.breakdowns:
            keys = []
            for lo, hi in self.depth_bins:
                rng = depth_bin_area(lo, hi)
                area = dataclasses.replace(
                    rng, key=f'{base.key}/{rng.key}', within=() if not base.restricted else (base,)
                )
                keys.append(area.key)
                metrics.update(self._breakdown(evaluator, area, None))
            table.append(self._breakdown_table(keys, metrics, f'depth (camera z, {base.key})'))

    @staticmethod
    def _breakdown(
        evaluator: VoDEvaluator, area: EvalArea, frames: Optional[np.ndarray]
    ) -> Dict[str, float]:
        """3D AP per class and mean in one breakdown group."""
        return evaluator.evaluate(areas=[area], metrics=('3d',), frames=frames)

    @staticmethod
    def _breakdown_table(keys: Sequence[str], metrics: Dict[str, float], what: str) -> str:
        header = ''.join(f'{c:>12}' for c in EVAL_CLASSES + ('mean',))
        lines = [f'3D AP (R11) by {what}:', f'{"":<28}' + header]
        for key in keys:
            if f'{key}/mAP_3d_R11' not in metrics:
                lines.append(f'{key:<28}' + f'{"(no samples)":>12}')
                continue
            # A class without ground truth in the group scores 0 (devkit convention); the
            # table shows '-' so that it does not read as a failed detection.
            has_gt = [metrics.get(f'{key}/{c}_num_gt', 1) > 0 for c in EVAL_CLASSES]
            vals = [
                metrics[f'{key}/{c}_3d_R11'] if ok else None for c, ok in zip(EVAL_CLASSES, has_gt)
            ]
            vals.append(metrics[f'{key}/mAP_3d_R11'] if any(has_gt) else None)
            lines.append(
                f'{key:<28}'
                + ''.join('{:>12}'.format('-') if v is None else f'{v:>12.2f}' for v in vals)
            )
        return '\n'.join(lines)
