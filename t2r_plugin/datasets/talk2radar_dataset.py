"""``Talk2RadarDataset``: one sample per (frame, prompt, referred objects).

Boxes are in the point-sensor frame; prompt text / id / tags go to the sample's metainfo. The
info file is read by :class:`~t2r_plugin.datasets.vod_dataset.VoDDataset`, the shared reader
(checks, calibration, camera -> point-sensor boxes, class mapping, empty-sample filter); this
class adds the prompt fields.
"""

from __future__ import annotations

import os.path as osp
from typing import Dict, List, Union

import numpy as np
from mmdet3d.registry import DATASETS

from t2r_plugin.datasets.distractors import distractor_label, frame_distractors
from t2r_plugin.datasets.prompt_tags import infer_prompt_tags
from t2r_plugin.datasets.vod_dataset import VoDDataset
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.safe_load import (
    TALK2RADAR_ID_KEYS,
    TALK2RADAR_REQUIRED_KEYS,
    VOD_ID_KEYS,
    VOD_REQUIRED_KEYS,
    check_info_samples,
    load_info_file,
)


@DATASETS.register_module()
class Talk2RadarDataset(VoDDataset):
    """Talk2Radar info files (``t2r create-data``) as an mmdet3d dataset.

    Each item is one prompt of one frame; its ground truth are the objects the prompt refers
    to. Boxes are stored in the rectified camera frame and converted here to the point-sensor
    (radar or LiDAR) frame with the frame's own ``lidar2cam``
    (:func:`t2r_plugin.io.geometry.camera_to_sensor_boxes`: the yaw turns with the frame).
    Labels are recomputed from the class strings against ``metainfo['classes']``, so the same
    info file serves any class set; other classes are dropped from the ground truth.

    Per sample the pipeline input holds, besides mmdet3d's usual keys, ``prompt`` (str),
    ``prompt_id`` (``'<frame>_<k>'``), ``prompt_tags`` (list of motion / depth / velocity),
    ``frame_id``, and ``lidar2cam`` / ``cam2img`` / ``lidar2img`` (4x4 arrays); list them in
    ``Pack3DDetInputs(meta_keys=...)`` to get them into ``Det3DDataSample.metainfo``.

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
        filter_empty_gt: In training, drop samples whose prompt refers to no object of the
            configured classes (logged with their count). Evaluation (``test_mode``) keeps
            every sample.
        test_mode: Evaluation mode. The test split of the release (infos with
            ``metainfo.has_labels`` False: prompts, no instances) is read in this mode only.
        frame_distractors: In training, add to every sample's ground truth the objects of its
            frame that its prompt leaves out
            (:func:`~t2r_plugin.datasets.distractors.frame_distractors`), labelled
            ``-2 - class`` (:func:`~t2r_plugin.datasets.distractors.distractor_label`), for
            the referent loss of ``TextConditioned3DDetector``, which takes them out before
            the head's loss. ``True``: the referents of the frame's other prompts in this
            file (the synthetic sets have several prompts per frame; the release has one, so
            none). A path (relative to ``data_root`` unless absolute): also every object of
            each frame in that VoD info file (``t2r create-data --no-prompts`` of the VoD
            release's ``label_2``, which holds every object). ``False``: none. Only
            text-conditioned detectors can train on such samples (a stock detector's head
            would read the negative labels). Evaluation ignores it.
        **kwargs: Passed to :class:`~mmdet3d.datasets.Det3DDataset`.
    """

    DATASET = 'Talk2Radar'
    REQUIRED_KEYS = TALK2RADAR_REQUIRED_KEYS
    ID_KEYS = TALK2RADAR_ID_KEYS
    EMPTY_SAMPLE = 'whose prompt refers to no {classes} object'

    def __init__(self, *args, frame_distractors: Union[bool, str] = False, **kwargs) -> None:
        if not isinstance(frame_distractors, (bool, str)):
            raise TypeError(
                f'Talk2RadarDataset: frame_distractors must be a bool or the path of a VoD info '
                f'file, got {frame_distractors!r}'
            )
        self.frame_distractors = frame_distractors
        super().__init__(*args, **kwargs)

    def prepare_samples(self, samples: List[dict]) -> List[dict]:
        """With ``frame_distractors`` in training: each sample's ``distractors`` (instances)."""
        if not self.frame_distractors or self.test_mode:
            return samples
        objects = None
        if isinstance(self.frame_distractors, str):
            objects = self._frame_objects(self.frame_distractors)
        for sample, distractors in zip(samples, frame_distractors(samples, objects)):
            sample['distractors'] = distractors
        return samples

    def _frame_objects(self, path: str) -> Dict[str, List[dict]]:
        """``frame_id -> instances`` of a VoD info file (checked as VoDDataset reads it)."""
        if not osp.isabs(path):
            path = osp.join(self.data_root or '', path)
        if not osp.isfile(path):
            raise InvalidInputError(
                f'{path}: frame_distractors info file not found (write it with '
                f'`t2r create-data --no-prompts` from the VoD release of the same frames)'
            )
        raw = load_info_file(path)  # an allowlist unpickler: runs no code
        _, frames = check_info_samples(raw, path, VOD_REQUIRED_KEYS, VOD_ID_KEYS, 'VoD')
        return {f['frame_id']: list(f['instances']) for f in frames}

    def parse_ann_info(self, info: dict) -> dict:
        """The referents (as :class:`VoDDataset`), then the sample's distractors, if any."""
        ann = super().parse_ann_info(info)
        distractors = info.get('distractors')
        if not distractors:
            return ann
        boxes, labels, _ = self._boxes_of(info, distractors)
        if len(labels):
            ann['gt_bboxes_3d'] = ann['gt_bboxes_3d'].cat([ann['gt_bboxes_3d'], boxes])
            ann['gt_labels_3d'] = np.concatenate([ann['gt_labels_3d'], distractor_label(labels)])
        return ann

    def parse_data_info(self, info: dict) -> dict:
        """Absolute point path, calibration arrays, prompt fields and annotations."""
        if info.get('prompt_tags') is None:
            info['prompt_tags'] = infer_prompt_tags(info['prompt'])
        return super().parse_data_info(info)
