"""``BaseVoDMetric``: the VoD protocol on the samples of an info file.

What ``Talk2RadarMetric`` (:mod:`~t2r_plugin.evaluation.metrics.talk2radar_metric`) and
``VoDMetric`` (:mod:`~t2r_plugin.evaluation.metrics.vod_metric`, plain VoD detection) share:
the metric converts predictions to KITTI camera labels with the sample's calibration
(:func:`~t2r_plugin.evaluation.functional.annotations.predictions_to_annotation`), round-trips
ground truth and predictions through the label-line format (so the figures equal the official
devkit run on the files it can write), optionally writes both as label files, and computes
with :class:`~t2r_plugin.evaluation.functional.vod_eval.VoDEvaluator`.
"""

from __future__ import annotations

import os.path as osp
from collections import Counter
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from mmengine.logging import print_log

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.evaluation.functional.annotations import (
    annotation_from_instances,
    annotation_lines,
    predictions_to_annotation,
    round_trip,
    write_annotation,
)
from t2r_plugin.evaluation.functional.label_dirs import (
    check_label_output_dirs,
    ground_truth_dirs,
    prepare_output_dir,
    write_label_folder,
)
from t2r_plugin.evaluation.functional.vod_eval import (
    ALL_METRICS,
    DEFAULT_DEVKIT,
    VoDEvaluator,
    check_devkit,
    format_table,
)
from t2r_plugin.evaluation.functional.vod_eval import METRICS as VOD_METRICS
from t2r_plugin.evaluation.metrics.base import InfoFileMetric, sample_field
from t2r_plugin.io.file_names import check_file_id, id_file_path
from t2r_plugin.io.outputs import check_replaceable_dir, replace_dir

LABEL_FILE_NAMES = ('auto', 'frame_id', 'prompt_id', 'sample_idx')


def python_numbers(figures: Dict[str, object]) -> Dict[str, float]:
    """The figures as plain Python numbers: ``int`` for integers, ``float`` otherwise.

    mmengine logs only Python scalars reliably: a numpy integer ends up as null in the JSON
    scalar log of ``mim test``.

    Raises:
        TypeError: A figure is not a number.
    """
    out: Dict[str, float] = {}
    for key, value in figures.items():
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
            raise TypeError(f'figure {key!r} is {type(value).__name__}, not a number')
        out[key] = int(value) if isinstance(value, (int, np.integer)) else float(value)
    return out


class BaseVoDMetric(InfoFileMetric):
    """The VoD protocol on the samples of an info file: what every VoD-style metric shares.

    Reads the split's info file, converts each sample's predictions to a KITTI camera
    annotation with the sample's calibration, round-trips ground truth and predictions through
    the label-line format, optionally writes both as label files, and evaluates them with
    :class:`~t2r_plugin.evaluation.functional.vod_eval.VoDEvaluator` (EAA and DCA). Subclasses add
    figures through :meth:`_add_figures` and may require a ``metainfo.dataset``
    (:attr:`DATASET`).

    Args:
        ann_file: The split's info file (docs/info_format.md) whose ground truth and
            calibration are used. None (the Talk2Radar configs): the info file of the dataset
            evaluated, which mmengine's validation and test loops pass on in ``dataset_meta``
            (``Talk2RadarDataset`` puts its ``ann_file`` there).
        pred_label_dir: If set, write each sample's predictions there as a KITTI label file
            with the score column (e.g. for submission or for the official devkit).
        gt_label_dir: If set, write each sample's ground truth there (15 columns), so that
            ``t2r eval`` or the devkit can be run on the same frames.
        label_file_names: How written files are named: ``frame_id``, ``prompt_id``,
            ``sample_idx``, or ``auto`` (frame id when every evaluated frame has one sample,
            else prompt id).
        metrics: Any of ``3d``, ``bev``, ``2d`` (image-box AP), ``aos``.
        format_only: Compute nothing: write each sample's predictions as a KITTI label file
            (16 columns, named by ``label_file_names``) into ``submission_dir``, e.g. for the
            test split, whose labels are not public (its infos need no instances). The folder
            is replaced as a whole once every file is written.
        submission_dir: Folder of the ``format_only`` label files (required with it).
        collect_device: See :class:`mmengine.evaluator.BaseMetric`.
        prefix: Key prefix (the subclass's ``default_prefix`` when None).
        backend_args: File backend arguments for loading ``ann_file``.
        devkit: Which VoD devkit's figures: ``'repository'`` (default) or ``'pypi-1.0.3'``
            (:class:`~t2r_plugin.evaluation.functional.vod_eval.VoDEvaluator`, docs/evaluation.md).
    """

    def __init__(
        self,
        ann_file: Optional[str] = None,
        pred_label_dir: Optional[str] = None,
        gt_label_dir: Optional[str] = None,
        label_file_names: str = 'auto',
        metrics: Sequence[str] = VOD_METRICS,
        format_only: bool = False,
        submission_dir: Optional[str] = None,
        collect_device: str = 'cpu',
        prefix: Optional[str] = None,
        backend_args: Optional[dict] = None,
        devkit: str = DEFAULT_DEVKIT,
    ) -> None:
        super().__init__(
            ann_file, collect_device=collect_device, prefix=prefix, backend_args=backend_args
        )
        self.devkit = check_devkit(devkit)
        if format_only and not submission_dir:
            raise ValueError(f'{type(self).__name__}: format_only=True needs submission_dir')
        self.format_only = bool(format_only)
        self.submission_dir = submission_dir
        if label_file_names not in LABEL_FILE_NAMES:
            raise ValueError(
                f'label_file_names must be one of {LABEL_FILE_NAMES}, got {label_file_names!r}'
            )
        bad = [m for m in metrics if m not in ALL_METRICS]
        if bad or not metrics:
            raise ValueError(f'metrics must be a non-empty subset of {ALL_METRICS}, got {metrics}')
        self.pred_label_dir = pred_label_dir
        self.gt_label_dir = gt_label_dir
        self.label_file_names = label_file_names
        self.metrics = tuple(metrics)

    # ------------------------------------------------------------------ info file
    def _check_info_file(self, data: dict) -> None:
        """Refuse a split without labels (unless ``format_only``); check the output folders."""
        if (data.get('metainfo') or {}).get('has_labels') is False and not self.format_only:
            # Every figure would be 0 (no ground truth): a wrong number, not a result.
            raise InvalidInputError(
                f'{self.ann_file}: this split has no labels (VoD test labels are not public), so '
                f'there is nothing to evaluate; evaluate the val split (its info file as '
                f'test_dataloader.dataset.ann_file) or write predictions for submission with '
                f'format_only=True and submission_dir=DIR'
            )
        self._check_output_dirs(data)

    def _output_dirs(self) -> List[Tuple[str, str]]:
        """``(argument, folder)`` of every folder this metric writes label files into."""
        dirs = [
            ('pred_label_dir', self.pred_label_dir),
            ('gt_label_dir', self.gt_label_dir),
            ('submission_dir', getattr(self, 'submission_dir', None)),
        ]
        return [(what, str(folder)) for what, folder in dirs if folder]

    def _check_output_dirs(self, data: dict) -> None:
        """Before any work: no output folder overlaps the ground truth or another output."""
        outputs = self._output_dirs()
        if not outputs:
            return
        source = f'{type(self).__name__} ({self.ann_file})'
        check_label_output_dirs(outputs, ground_truth_dirs(data), source)
        if self.format_only:  # a folder of someone's files is never replaced
            check_submission_dir(self.submission_dir)
        for what, folder in outputs:
            prepare_output_dir(folder, what, source)

    def _class_names(self) -> List[str]:
        meta = self.dataset_meta or {}
        classes = list(meta.get('classes', []) or [])
        if not classes:
            classes = list(self.metainfo.get('classes', []) or [])
        if not classes:
            raise InvalidInputError(
                f'{self.ann_file}: no class names (neither dataset_meta nor metainfo.classes)'
            )
        return classes

    def _camera(self, info: dict) -> Tuple[np.ndarray, np.ndarray, Tuple[int, int]]:
        """lidar2cam (4, 4), cam2img (4, 4) and (height, width) of the sample's CAM2."""
        source = f'{self.ann_file} (sample_idx {info["sample_idx"]})'
        try:
            cam = info['images']['CAM2']
            lidar2cam = np.asarray(cam['lidar2cam'], dtype=np.float64)
            cam2img = np.asarray(cam['cam2img'], dtype=np.float64)
            size = (int(cam['height']), int(cam['width']))
        except (KeyError, TypeError, ValueError) as err:
            raise InvalidInputError(
                f'{source}: images.CAM2 needs lidar2cam, cam2img, height and width ({err!r})'
            ) from None
        if lidar2cam.shape != (4, 4) or cam2img.shape not in ((4, 4), (3, 4)):
            raise InvalidInputError(
                f'{source}: lidar2cam has shape {lidar2cam.shape} (expected 4x4), cam2img '
                f'{cam2img.shape} (expected 4x4 or 3x4)'
            )
        return lidar2cam, cam2img, size

    # ------------------------------------------------------------------ BaseMetric
    def process(self, data_batch: dict, data_samples: Sequence) -> None:
        """Convert each sample's ``pred_instances_3d`` to a KITTI camera annotation.

        Args:
            data_batch: Unused.
            data_samples: Model outputs (dicts or ``Det3DDataSample``) with ``sample_idx`` and
                ``pred_instances_3d`` (``bboxes_3d``, ``scores_3d``, ``labels_3d``).
        """
        classes = self._class_names()
        for sample in data_samples:
            sample_idx = int(sample_field(sample, 'sample_idx'))
            info = self._info(sample_idx)
            pred = sample_field(sample, 'pred_instances_3d')
            lidar2cam, cam2img, size = self._camera(info)
            anno = predictions_to_annotation(
                sample_field(pred, 'bboxes_3d'),
                sample_field(pred, 'scores_3d'),
                sample_field(pred, 'labels_3d'),
                classes,
                lidar2cam,
                cam2img,
                size,
                source=f'{self.ann_file} (sample_idx {sample_idx})',
            )
            self.results.append(dict(sample_idx=sample_idx, pred=anno))

    def _predictions_by_sample(self, results: List[dict]) -> Dict[int, dict]:
        """``sample_idx -> processed result``.

        Raises:
            InvalidInputError: A sample was predicted twice.
        """
        by_idx: Dict[int, dict] = {}
        for res in results:
            if res['sample_idx'] in by_idx:
                raise InvalidInputError(
                    f'{self.ann_file}: sample_idx {res["sample_idx"]} was predicted twice'
                )
            by_idx[res['sample_idx']] = res
        return by_idx

    def compute_metrics(self, results: List[dict]) -> Dict[str, float]:
        """Figures for the processed samples (keys in docs/evaluation.md).

        With ``format_only``: the submission files instead (``num_samples`` only).
        """
        if self.format_only:
            return self._write_submission(results)
        if not results:
            print_log(
                f'{type(self).__name__}: no predictions were processed', logger='current', level=30
            )
            return {}
        by_idx = self._predictions_by_sample(results)
        order = sorted(by_idx)
        infos = [self._info(i) for i in order]
        gts = [
            round_trip(
                annotation_from_instances(
                    info.get('instances', []), f'{self.ann_file} (sample_idx {info["sample_idx"]})'
                ),
                with_score=False,
            )
            for info in infos
        ]
        dts = [round_trip(by_idx[i]['pred']) for i in order]
        self._write_labels(infos, gts, dts)

        evaluator = VoDEvaluator(gts, dts, devkit=self.devkit)
        metrics: Dict[str, float] = dict(evaluator.evaluate(metrics=self.metrics))
        metrics['num_samples'] = len(order)
        table = [format_table(metrics)]
        self._add_figures(evaluator, infos, metrics, table)
        print_log('\n'.join(table), logger='current')
        return python_numbers(metrics)

    def _add_figures(
        self,
        evaluator: VoDEvaluator,
        infos: Sequence[dict],
        metrics: Dict[str, float],
        table: List[str],
    ) -> None:
        """Add a subclass's figures to ``metrics`` and its lines to ``table`` (none here).

        Args:
            evaluator: The evaluator of all processed samples, in ``infos`` order.
            infos: The info of each evaluated sample.
            metrics: The figures so far (changed in place).
            table: The text blocks logged at the end (changed in place).
        """

    # ------------------------------------------------------------------ label files
    def _file_names(self, infos: Sequence[dict]) -> List[str]:
        mode = self.label_file_names
        if mode == 'auto':
            frames = Counter(str(info.get('frame_id')) for info in infos)
            mode = (
                'frame_id'
                if all(n == 1 for n in frames.values())
                and all(info.get('frame_id') is not None for info in infos)
                else 'prompt_id'
            )
        names = [str(info.get(mode)) for info in infos]
        for info in infos:  # ids become file names: none may leave the folder
            if info.get(mode) is not None:
                where = f'{self.ann_file} (sample_idx {info.get("sample_idx")})'
                check_file_id(info.get(mode), mode, where)
        if any(info.get(mode) is None for info in infos) or len(set(names)) != len(names):
            raise InvalidInputError(
                f'{self.ann_file}: cannot name label files by {mode!r}: missing or repeated '
                f'values; use label_file_names="sample_idx"'
            )
        return names

    def _write_labels(
        self, infos: Sequence[dict], gts: Sequence[dict], dts: Sequence[dict]
    ) -> None:
        if not (self.pred_label_dir or self.gt_label_dir):
            return
        names = self._file_names(infos)
        for folder, annos, with_score in (
            (self.pred_label_dir, dts, True),
            (self.gt_label_dir, gts, False),
        ):
            if not folder:
                continue
            write_label_folder(  # all files or none
                folder,
                {
                    name: ''.join(line + '\n' for line in annotation_lines(anno, with_score))
                    for name, anno in zip(names, annos)
                },
            )
            print_log(
                f'{type(self).__name__}: wrote {len(annos)} label files to {folder}',
                logger='current',
            )

    def _write_submission(self, results: List[dict]) -> Dict[str, float]:
        """Write one 16-column KITTI label file per sample into ``submission_dir``.

        The files go to a sibling folder first, which then replaces ``submission_dir``: a run
        that fails midway leaves an earlier submission as it was. Only a folder that is
        missing, empty or an earlier submission (it holds :data:`SUBMISSION_MARKER`) is
        replaced (:func:`check_submission_dir`, also called when the info file is read, before
        any work).

        Raises:
            InvalidInputError: No predictions, or a sample predicted twice.
        """
        by_idx = self._predictions_by_sample(results)
        if not by_idx:
            raise InvalidInputError(
                f'{self.ann_file}: no predictions were processed, nothing to write to '
                f'{self.submission_dir}'
            )
        order = sorted(by_idx)
        names = self._file_names([self._info(i) for i in order])
        target = check_submission_dir(self.submission_dir)
        with replace_dir(target) as staging:
            with open(osp.join(staging, SUBMISSION_MARKER), 'w', encoding='utf-8') as f:
                f.write(f'KITTI label files written by {type(self).__name__} (format_only)\n')
            for name, idx in zip(names, order):
                pred = round_trip(by_idx[idx]['pred'])
                path = id_file_path(staging, name, '.txt', self.label_file_names, self.ann_file)
                write_annotation(path, pred, with_score=True)
        print_log(
            f'{type(self).__name__}: wrote {len(order)} KITTI label files (format_only, no '
            f'metrics) to {target}',
            logger='current',
        )
        return {'num_samples': len(order)}


#: The file a submission folder holds: ``format_only`` replaces only a folder with it (or an
#: empty or missing one), never a folder of other files given by mistake.
SUBMISSION_MARKER = '.t2r-submission'


def check_submission_dir(path: str) -> str:
    """The absolute ``submission_dir``, if it may be (re)written; its parent is created.

    Raises:
        InvalidInputError: A file at ``path``, or a non-empty folder that is not an earlier
            submission (no :data:`SUBMISSION_MARKER`).
    """
    return check_replaceable_dir(
        path, True, (SUBMISSION_MARKER,), 'submission folder', 'format_only (submission_dir)'
    )
