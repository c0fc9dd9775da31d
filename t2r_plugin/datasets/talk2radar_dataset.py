"""``Talk2RadarDataset``: one sample per (frame, prompt, referred objects).

Boxes are in the point-sensor frame; prompt text / id / tags go to the sample's metainfo. The
info file is read by :class:`~t2r_plugin.datasets.vod_dataset.VoDDataset`, the shared reader
(checks, calibration, camera -> point-sensor boxes, class mapping, empty-sample filter); this
class adds the prompt fields.
"""

from __future__ import annotations

from mmdet3d.registry import DATASETS

from t2r_plugin.datasets.prompt_tags import infer_prompt_tags
from t2r_plugin.datasets.vod_dataset import VoDDataset
from t2r_plugin.io.safe_load import TALK2RADAR_ID_KEYS, TALK2RADAR_REQUIRED_KEYS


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
        **kwargs: Passed to :class:`~mmdet3d.datasets.Det3DDataset`.
    """

    DATASET = 'Talk2Radar'
    REQUIRED_KEYS = TALK2RADAR_REQUIRED_KEYS
    ID_KEYS = TALK2RADAR_ID_KEYS
    EMPTY_SAMPLE = 'whose prompt refers to no {classes} object'

    def parse_data_info(self, info: dict) -> dict:
        """Absolute point path, calibration arrays, prompt fields and annotations."""
        if info.get('prompt_tags') is None:
            info['prompt_tags'] = infer_prompt_tags(info['prompt'])
        return super().parse_data_info(info)
