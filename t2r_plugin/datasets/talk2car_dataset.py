"""``Talk2CarDataset``: one sample per Talk2Car command, on mmdet3d's nuScenes dataset.

The info files are ``t2r create-data --dataset talk2car`` output (mmdet3d's v2 nuScenes info
layout plus the command; docs/talk2car.md), so every mmdet3d nuScenes transform
(``LoadPointsFromFile``, ``LoadPointsFromMultiSweeps``, ...) reads them. Several commands may
share one nuScenes frame; each is its own sample whose ground truth is the referred object.
"""

from __future__ import annotations

import os.path as osp
from typing import Callable, List, Optional, Union

import numpy as np
from mmdet3d.datasets import NuScenesDataset
from mmdet3d.registry import DATASETS
from mmengine.logging import print_log

from t2r_plugin.datasets.talk2car_converter import DETECTION_CLASSES
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.file_names import check_file_id
from t2r_plugin.io.safe_load import check_sample_idx, info_data_root, load_info_file

_REQUIRED_KEYS = ('sample_idx', 'token', 'prompt', 'prompt_id', 'lidar_points', 'instances')


@DATASETS.register_module()
class Talk2CarDataset(NuScenesDataset):
    """Talk2Car info files as an mmdet3d dataset (LiDAR frame boxes, ``box_type_3d='LiDAR'``).

    Labels are recomputed from each instance's ``name`` (the nuScenes detection class of the
    referred object, or its category when it has none) against ``metainfo['classes']``, so any
    class list works, e.g. ``('car', 'pedestrian')`` or one class for class-agnostic
    grounding; referents of other classes are ignored in training (label -1).

    Per sample the pipeline input holds, besides mmdet3d's nuScenes keys, ``prompt`` (the
    command text), ``prompt_id`` (the command token), ``frame_id`` / ``token`` (the nuScenes
    sample) and ``lidar2cam`` / ``cam2img`` / ``lidar2img`` of the front camera (4x4); list them
    in ``Pack3DDetInputs(meta_keys=...)`` to get them into ``Det3DDataSample.metainfo``.

    Args:
        data_root: nuScenes root (the paths in the infos are relative to it). None takes the
            ``data_root`` written into the info file.
        ann_file: Info file (relative to ``data_root`` unless absolute).
        metainfo: ``dict(classes=...)``; defaults to the 10 nuScenes detection classes.
        data_prefix: Folders of the key-frame LiDAR files (``pts``), the sweeps (``sweeps``)
            and the camera images, relative to ``data_root`` (nuScenes' layout by default).
        pipeline: Transforms.
        modality: ``dict(use_lidar=True, use_camera=False)``.
        default_cam_key: The camera of the commands.
        box_type_3d: ``'LiDAR'``.
        filter_empty_gt: In training, drop samples whose referent is not of a configured class
            (logged with their count); evaluation keeps every sample.
        test_mode: Evaluation mode.
        with_velocity: Append the referent's (vx, vy) to its box (9-d boxes, nuScenes heads);
            False gives 7-d boxes.
        **kwargs: Passed to :class:`~mmdet3d.datasets.NuScenesDataset`.
    """

    METAINFO = dict(classes=DETECTION_CLASSES, version='v1.0-trainval')

    def __init__(
        self,
        data_root: Optional[str] = None,
        ann_file: str = '',
        metainfo: Optional[dict] = None,
        data_prefix: dict = dict(
            pts='samples/LIDAR_TOP',
            sweeps='sweeps/LIDAR_TOP',
            img='',
            CAM_FRONT='samples/CAM_FRONT',
        ),
        pipeline: List[Union[dict, Callable]] = [],
        modality: dict = dict(use_lidar=True, use_camera=False),
        default_cam_key: str = 'CAM_FRONT',
        box_type_3d: str = 'LiDAR',
        filter_empty_gt: bool = True,
        test_mode: bool = False,
        with_velocity: bool = True,
        **kwargs,
    ) -> None:
        if data_root is None:
            data_root = self._data_root_from_file(ann_file)
        classes = (metainfo or {}).get('classes')
        # Labels are recomputed from the class names, so any class list maps one to one.
        self.METAINFO = dict(
            classes=tuple(classes) if classes is not None else DETECTION_CLASSES,
            version='v1.0-trainval',
        )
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
            with_velocity=with_velocity,
            **kwargs,
        )
        # The metric evaluates the info file of the dataset it is given (`dataset_meta`).
        self._metainfo['ann_file'] = self.ann_file

    @staticmethod
    def _data_root_from_file(ann_file: str) -> str:
        if not osp.isfile(ann_file):
            raise InvalidInputError(
                f'{ann_file}: info file not found (run `t2r create-data --dataset talk2car`), '
                f'and no data_root was given'
            )
        return info_data_root(ann_file)  # an allowlist unpickler: runs no code

    def load_data_list(self) -> List[dict]:
        """Load and check the info file (a clear error for a missing or foreign file)."""
        if not osp.isfile(self.ann_file):
            raise InvalidInputError(
                f'{self.ann_file}: info file not found (write it with '
                f'`t2r create-data --dataset talk2car`)'
            )
        raw = load_info_file(self.ann_file)  # an allowlist unpickler: runs no code
        if not isinstance(raw, dict) or 'data_list' not in raw or 'metainfo' not in raw:
            raise InvalidInputError(
                f'{self.ann_file}: not a Talk2Car info file (expected a dict with metainfo and '
                f'data_list)'
            )
        if raw['metainfo'].get('dataset') != 'Talk2Car':
            raise InvalidInputError(
                f'{self.ann_file}: metainfo.dataset is {raw["metainfo"].get("dataset")!r}, '
                f'expected "Talk2Car"'
            )
        for key, value in raw['metainfo'].items():  # configured classes take priority
            if key != 'classes':
                self._metainfo.setdefault(key, value)
        data_list = []
        for i, info in enumerate(raw['data_list']):
            missing = [k for k in _REQUIRED_KEYS if k not in info]
            if missing:
                raise InvalidInputError(
                    f'{self.ann_file}: data_list[{i}] lacks {", ".join(missing)}'
                )
            where = f'{self.ann_file}: data_list[{i}]'
            check_sample_idx(info['sample_idx'], where)
            for key in ('prompt_id', 'token', 'frame_id'):  # ids that become file names
                if key in info:
                    check_file_id(info[key], key, where)
            data_list.append(self.parse_data_info(info))
        return data_list

    def parse_data_info(self, info: dict) -> dict:
        """Labels from the class names, the front camera's matrices, then mmdet3d's parsing."""
        classes = list(self.metainfo['classes'])
        for inst in info['instances']:
            label = classes.index(inst['name']) if inst['name'] in classes else -1
            inst['bbox_label'] = inst['bbox_label_3d'] = label
        info.setdefault('frame_id', info['token'])
        cam = info.get('images', {}).get(self.default_cam_key)
        if cam is not None:
            for key in ('lidar2cam', 'cam2img', 'lidar2img'):
                info[key] = np.asarray(cam[key], dtype=np.float64)
        return super().parse_data_info(info)

    def parse_ann_info(self, info: dict) -> dict:
        """The referent as ``gt_bboxes_3d`` (LiDAR boxes, bottom centre) and ``gt_labels_3d``.

        Instances of unconfigured classes (label -1) are dropped; the raw ``instances`` are
        kept.
        """
        ann_info = super().parse_ann_info(info)
        keep = ann_info['gt_labels_3d'] >= 0
        ann_info['gt_bboxes_3d'] = ann_info['gt_bboxes_3d'][keep]
        for key, value in list(ann_info.items()):
            if key not in ('gt_bboxes_3d', 'instances') and isinstance(value, np.ndarray):
                if value.shape[:1] == keep.shape:
                    ann_info[key] = value[keep]
        return ann_info

    def filter_data(self) -> List[dict]:
        """In training with ``filter_empty_gt``, drop samples without a configured referent."""
        if self.test_mode or not self.filter_empty_gt:
            return self.data_list
        kept = [d for d in self.data_list if len(d['ann_info']['gt_labels_3d']) > 0]
        dropped = len(self.data_list) - len(kept)
        if not kept:
            raise InvalidInputError(
                f'{self.ann_file}: none of its {len(self.data_list)} commands refers to an object '
                f'of the configured classes {list(self.metainfo["classes"])} with LiDAR points; '
                f'nothing to train on'
            )
        if dropped:
            print_log(
                f'Talk2CarDataset: dropped {dropped} of {len(self.data_list)} training commands '
                f'whose referred object is not one of {list(self.metainfo["classes"])} (or has '
                f'no LiDAR point)',
                logger='current',
            )
        return kept
