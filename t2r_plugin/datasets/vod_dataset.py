"""``VoDDataset``: View-of-Delft frames with every annotated object, and the shared info reader.

:class:`VoDDataset` reads the info files of ``t2r create-data --no-prompts`` (one sample per
frame, every ``label_2`` object; docs/info_format.md). It is also the reader that
:class:`~t2r_plugin.datasets.talk2radar_dataset.Talk2RadarDataset` builds on: the info-file
checks, the calibration arrays, the camera -> point-sensor box conversion with each frame's own
calibration, the class mapping and the empty-sample filter are written once, here; a subclass
names its ``metainfo.dataset`` (:attr:`VoDDataset.DATASET`), the keys every sample must hold
and the ids that name files.
"""

from __future__ import annotations

import os.path as osp
from typing import Callable, List, Optional, Sequence, Tuple, Union

import numpy as np
from mmdet3d.datasets import Det3DDataset
from mmdet3d.registry import DATASETS
from mmdet3d.structures import Box3DMode, CameraInstance3DBoxes, LiDARInstance3DBoxes
from mmengine.logging import print_log

from t2r_plugin.datasets.distractors import count_referents
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.geometry import camera_to_sensor_boxes
from t2r_plugin.io.safe_load import (
    VOD_ID_KEYS,
    VOD_REQUIRED_KEYS,
    check_info_samples,
    info_data_root,
    load_info_file,
)


@DATASETS.register_module()
class VoDDataset(Det3DDataset):
    """View-of-Delft info files (``t2r create-data --no-prompts``) as an mmdet3d dataset.

    Each item is one frame; its ground truth are the frame's ``label_2`` objects of the
    configured classes. Boxes are stored in the rectified camera frame and converted here to
    the point-sensor (radar or LiDAR) frame with the frame's own ``lidar2cam``
    (:func:`t2r_plugin.io.geometry.camera_to_sensor_boxes`: the yaw turns with the frame).
    Labels are recomputed from the class strings against ``metainfo['classes']``, so the same
    info file serves any class set: the three VoD benchmark classes by default, e.g.
    ``metainfo=dict(classes=['Car', 'Pedestrian', 'Cyclist', 'bicycle'])`` for more. Objects of
    other classes stay in the info (label -1, for ``VoDMetric``, which treats them as the
    official evaluation does) and are left out of the training targets.

    Per sample the pipeline input holds, besides mmdet3d's usual keys, ``frame_id`` and
    ``lidar2cam`` / ``cam2img`` / ``lidar2img`` (4x4 arrays), and ``images`` with the image
    size, which ``CameraFOVFilter`` uses to keep the points the camera sees (as the VoD
    baselines do).

    Args:
        data_root: Dataset root (the paths in the infos are relative to it). None takes the
            ``data_root`` written into the info file.
        ann_file: Info file (relative to ``data_root`` unless absolute).
        metainfo: ``dict(classes=...)``; defaults to ``('Pedestrian', 'Cyclist', 'Car')``.
        data_prefix: Prefix of the point paths, relative to ``data_root``.
        pipeline: Transforms.
        modality: ``dict(use_lidar=True, use_camera=False)``.
        default_cam_key: Camera whose calibration is used (``'CAM2'``).
        box_type_3d: Box type of the ground truth (``'LiDAR'``: point-sensor frame).
        filter_empty_gt: In training, drop samples without an object of the configured
            classes (logged with their count). Evaluation (``test_mode``) keeps every sample.
        test_mode: Evaluation mode. The test split of the release (infos with
            ``metainfo.has_labels`` False: no instances) is read in this mode only.
        **kwargs: Passed to :class:`~mmdet3d.datasets.Det3DDataset`.
    """

    METAINFO = dict(
        classes=('Pedestrian', 'Cyclist', 'Car'),
        palette=[(106, 0, 228), (119, 11, 32), (165, 42, 42)],
    )
    #: ``metainfo.dataset`` of the info files this class reads.
    DATASET = 'VoD'
    #: Keys every ``data_list`` entry must hold.
    REQUIRED_KEYS: Tuple[str, ...] = VOD_REQUIRED_KEYS
    #: Keys whose values name files downstream (label files, pictures): checked to be plain
    #: names.
    ID_KEYS: Tuple[str, ...] = VOD_ID_KEYS
    #: Which training samples :meth:`filter_data` drops, for its log line.
    EMPTY_SAMPLE = 'that have no {classes} object'

    def __init__(
        self,
        data_root: Optional[str] = None,
        ann_file: str = '',
        metainfo: Optional[dict] = None,
        data_prefix: dict = dict(pts=''),
        pipeline: List[Union[dict, Callable]] = [],
        modality: dict = dict(use_lidar=True, use_camera=False),
        default_cam_key: str = 'CAM2',
        box_type_3d: str = 'LiDAR',
        filter_empty_gt: bool = True,
        test_mode: bool = False,
        **kwargs,
    ) -> None:
        self._data_root_given = data_root is not None
        if data_root is None:
            data_root = self._data_root_from_file(ann_file)
        classes = (metainfo or {}).get('classes')
        if classes is not None:
            # Det3DDataset maps configured classes onto METAINFO's; any class set is allowed
            # here because labels are recomputed from the class strings. The palette goes into
            # `metainfo` too: mmengine reads the class attribute for what is not given.
            palette = _palette(len(classes), self.METAINFO['palette'])
            self.METAINFO = dict(classes=tuple(classes), palette=palette)
            metainfo = dict(metainfo, palette=metainfo.get('palette', palette))
        super().__init__(
            data_root=data_root,
            ann_file=ann_file,
            metainfo=metainfo,
            data_prefix=data_prefix,
            pipeline=pipeline,
            modality=modality,
            default_cam_key=default_cam_key,
            box_type_3d=box_type_3d,
            filter_empty_gt=filter_empty_gt,
            test_mode=test_mode,
            **kwargs,
        )
        # The metric evaluates the info file of the dataset it is given (`dataset_meta`).
        self._metainfo['ann_file'] = self.ann_file

    @staticmethod
    def _data_root_from_file(ann_file: str) -> str:
        """The ``data_root`` written into an existing info file.

        ``''`` when there is no file: a missing file is reported when the data is loaded, not
        by ``lazy_init``.
        """
        if not osp.isfile(ann_file):
            return ''
        return info_data_root(ann_file)  # an allowlist unpickler: runs no code

    def load_data_list(self) -> List[dict]:
        """Load and check the info file (a clear error for a missing or foreign file)."""
        if not osp.isfile(self.ann_file):
            hint = (
                f'data_root {self.data_root!r}'
                if self._data_root_given
                else 'no data_root was given (with the Talk2Radar configs: `--cfg-options '
                "data_root=DIR`, which `runner_type='Talk2RadarRunner'` passes on; plain "
                '`Runner.from_cfg` does not: use `RUNNERS.build(cfg)`)'
            )
            raise InvalidInputError(
                f'{self.ann_file}: info file not found ({hint}); write it with `t2r create-data`'
            )
        raw = load_info_file(self.ann_file)  # an allowlist unpickler: runs no code
        if isinstance(raw, dict) and isinstance(raw.get('metainfo'), dict):
            self._check_dataset(raw['metainfo'].get('dataset'))  # with a hint per dataset
        # the checks every reader makes (t2r stats too): structure, keys, ids, values
        meta, samples = check_info_samples(
            raw, self.ann_file, self.REQUIRED_KEYS, self.ID_KEYS, self.DATASET
        )
        if not self.test_mode and meta.get('has_labels') is False:
            # The release's test frames (testing/) have no label_2: nothing to learn from.
            raise InvalidInputError(
                f'{self.ann_file}: the {meta.get("split", "test")!r} split has no '
                f'labels (VoD keeps its test labels private); train on the train split, '
                f'evaluate on val, and use this file with test_mode=True for predictions only'
            )
        for key, value in meta.items():  # configured classes take priority
            self._metainfo.setdefault(key, value)
        return [self.parse_data_info(info) for info in self.prepare_samples(samples)]

    def prepare_samples(self, samples: List[dict]) -> List[dict]:
        """Hook of subclasses that look across samples before each is parsed (identity)."""
        return samples

    def _check_dataset(self, dataset: object) -> None:
        """Refuse an info file of another dataset, saying which converter writes ours."""
        if dataset == self.DATASET:
            return
        hint = ''
        if self.DATASET == 'VoD' and dataset == 'Talk2Radar':
            hint = (
                ' (one sample per prompt, holding its referents only); convert the release '
                'with `t2r create-data --no-prompts` for one sample per frame with every object'
            )
        elif dataset == 'VoD':
            hint = ' (no prompts); convert the release without --no-prompts for prompts'
        raise InvalidInputError(
            f'{self.ann_file}: metainfo.dataset is {dataset!r}, expected "{self.DATASET}"{hint}'
        )

    def parse_data_info(self, info: dict) -> dict:
        """Absolute point path, calibration arrays and annotations."""
        cam = info['images'][self.default_cam_key]
        info['lidar2cam'] = np.asarray(cam['lidar2cam'], dtype=np.float64)
        info['cam2img'] = np.asarray(cam['cam2img'], dtype=np.float64)
        info['lidar2img'] = np.asarray(cam['lidar2img'], dtype=np.float64)
        if self.modality.get('use_camera') and cam.get('img_path') is None:
            raise InvalidInputError(
                f'{self.ann_file}: frame {info["frame_id"]} has no image_2 file but '
                f'modality.use_camera is set'
            )
        if cam.get('img_path') and not self.modality.get('use_camera'):
            # the camera view of the pictures (meta key img_path); with the camera as a model
            # input, mmdet3d joins data_prefix['img'] itself
            info['img_path'] = osp.join(self.data_root or '', cam['img_path'])
        if self.modality.get('use_lidar') and isinstance(info.get('sensors'), dict):
            # a multi-sensor sample (datasets/transforms/multi_sensor.py): every sensor's path
            # is joined as mmdet3d joins lidar_points' below
            for entry in info['sensors'].values():
                entry['lidar_path'] = osp.join(self.data_prefix.get('pts', ''), entry['lidar_path'])
        return super().parse_data_info(info)

    def parse_ann_info(self, info: dict) -> dict:
        """Ground truth of one sample in the point-sensor frame.

        Returns:
            dict with ``gt_bboxes_3d`` (:class:`LiDARInstance3DBoxes`, (K, 7): x, y, z of the
            bottom centre, l, w, h (m), yaw (rad)), ``gt_labels_3d`` (K,) int64,
            ``gt_bboxes`` (K, 4) image boxes (px), ``gt_bboxes_labels`` (K,), and the raw
            ``instances``. Instances whose class is not configured are dropped.
        """
        instances = info['instances']
        gt_bboxes_3d, labels, bboxes_2d = self._boxes_of(info, instances)
        for label in labels:
            self.num_ins_per_cat[label] += 1
        return dict(
            gt_bboxes_3d=gt_bboxes_3d,
            gt_labels_3d=labels,
            gt_bboxes=bboxes_2d,
            gt_bboxes_labels=labels,
            instances=instances,
        )

    def _boxes_of(self, info: dict, instances: Sequence[dict]):
        """3D boxes (``box_type_3d``), ``(K,)`` labels and ``(K, 4)`` image boxes of instances.

        Instances of a class that is not configured are dropped.
        """
        classes = list(self.metainfo['classes'])
        names = [inst['name'] for inst in instances]
        labels = np.array([classes.index(n) if n in classes else -1 for n in names], dtype=np.int64)
        keep = labels >= 0
        boxes = np.array([inst['bbox_3d'] for inst in instances], dtype=np.float32).reshape(-1, 7)
        bboxes_2d = np.array([inst['bbox'] for inst in instances], dtype=np.float32).reshape(-1, 4)
        gt_bboxes_3d = CameraInstance3DBoxes(boxes[keep])
        if self.box_mode_3d != Box3DMode.CAM:
            lidar2cam = np.asarray(info['images'][self.default_cam_key]['lidar2cam'])
            try:  # the yaw turns with the calibration (mmdet3d's default convert_to ignores it)
                sensor = camera_to_sensor_boxes(boxes[keep], lidar2cam)
            except ValueError as err:
                raise InvalidInputError(
                    f'{self.ann_file}: frame {info.get("frame_id")}: {err}'
                ) from None
            gt_bboxes_3d = LiDARInstance3DBoxes(sensor.astype(np.float32))
            if self.box_mode_3d != Box3DMode.LIDAR:  # e.g. depth: an axis swap about z
                gt_bboxes_3d = gt_bboxes_3d.convert_to(self.box_mode_3d)
        return gt_bboxes_3d, labels[keep], bboxes_2d[keep]

    def filter_data(self) -> List[dict]:
        """In training with ``filter_empty_gt``, drop samples without configured objects."""
        if self.test_mode or not self.filter_empty_gt:
            return self.data_list
        kept = [d for d in self.data_list if count_referents(d['ann_info']['gt_labels_3d']) > 0]
        dropped = len(self.data_list) - len(kept)
        if dropped:
            what = self.EMPTY_SAMPLE.format(classes=list(self.metainfo['classes']))
            print_log(
                f'{type(self).__name__}: dropped {dropped} of {len(self.data_list)} training '
                f'samples {what}',
                logger='current',
            )
        return kept


def _palette(n: int, base: Sequence) -> list:
    rng = np.random.default_rng(0)
    extra = [tuple(int(v) for v in rng.integers(0, 255, 3)) for _ in range(max(0, n - len(base)))]
    return list(base)[:n] + extra
