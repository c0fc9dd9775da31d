"""``VoDMetric``: the official View-of-Delft 3D detection benchmark inside mmdet3d.

Each evaluated sample is one VoD frame holding every ``label_2`` object (the info files of
``t2r create-data --no-prompts``), so the figures are those of the VoD devkit
(``vod.evaluation.Evaluation``) on the frames' label files: the VoD classes, the neighbour
and ``DontCare`` rules and the 40 px / occlusion filters all apply to the objects that the
info keeps with label -1 (:mod:`t2r_plugin.evaluation.functional.vod_eval`). What it shares with
``Talk2RadarMetric`` (info file, predictions to KITTI camera labels, label files, evaluator) is
:class:`~t2r_plugin.evaluation.metrics.BaseVoDMetric`.

mmdet3d's own KITTI metric gives near-zero radar figures on VoD (other IoU thresholds, KITTI's
difficulty levels, no driving corridor); this metric is the one to use for VoD.
"""

from __future__ import annotations

from typing import Optional, Sequence

from mmdet3d.registry import METRICS

from t2r_plugin.evaluation.functional.vod_eval import ALL_METRICS, DEFAULT_DEVKIT
from t2r_plugin.evaluation.metrics import BaseVoDMetric


@METRICS.register_module()
class VoDMetric(BaseVoDMetric):
    """VoD-exact 3D / BEV / 2D AP and AOS, R11 and R40, per class and mean, EAA and DCA.

    Result keys (with the ``VoD/`` prefix): ``{EAA,DCA}/{Car,Pedestrian,Cyclist}_{3d,bev,2d,
    aos}_{R11,R40}``, ``{EAA,DCA}/{mAP_3d,mAP_bev,mAP_2d,mAOS}_{R11,R40}``, ``{EAA,DCA}/
    <class>_num_gt`` and ``num_samples`` (docs/evaluation.md). The devkit itself reports the R11
    3D / BEV AP and AOS; the other figures are the ones it computes alongside.

    Args:
        ann_file: The split's VoD info file (``t2r create-data --no-prompts``,
            ``metainfo.dataset == 'VoD'``, docs/info_format.md). None (the VoD configs): the
            info file of the dataset evaluated (``VoDDataset`` names it in its metainfo).
        pred_label_dir: If set, write each frame's predictions there as
            ``<frame_id>.txt`` KITTI label files with the score column (the devkit's
            ``result_path``, or a submission).
        gt_label_dir: If set, write each frame's ground truth there (15 columns), every object
            of its ``label_2`` file.
        metrics: Any of ``3d``, ``bev``, ``2d`` (image-box AP), ``aos``.
        format_only: Compute nothing: write each frame's predictions as ``<frame_id>.txt``
            (16 columns) into ``submission_dir``, e.g. for the test split (``testing/``, whose
            labels VoD keeps private); the folder is replaced as a whole once complete.
        submission_dir: Folder of the ``format_only`` label files (required with it).
        collect_device: See :class:`mmengine.evaluator.BaseMetric`.
        prefix: Key prefix, default ``VoD``.
        backend_args: File backend arguments for loading ``ann_file``.
        devkit: ``'repository'`` (default: the devkit's repository) or ``'pypi-1.0.3'`` (the
            PyPI ``vod-tudelft`` 1.0.3 with its +0.01 offsets); docs/evaluation.md.
    """

    default_prefix = 'VoD'
    DATASET = 'VoD'

    def __init__(
        self,
        ann_file: Optional[str] = None,
        pred_label_dir: Optional[str] = None,
        gt_label_dir: Optional[str] = None,
        metrics: Sequence[str] = ALL_METRICS,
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
            label_file_names='frame_id',
            metrics=metrics,
            format_only=format_only,
            submission_dir=submission_dir,
            collect_device=collect_device,
            prefix=prefix,
            backend_args=backend_args,
            devkit=devkit,
        )
