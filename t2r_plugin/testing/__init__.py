"""Helpers for the tests and benchmarks of t2r-plugin, in the manner of :mod:`mmdet3d.testing`.

Everything here builds real inputs for real modules; nothing stands in for the code under
test. One module per job:

* :mod:`~t2r_plugin.testing.synthetic`: a synthetic Talk2Radar set on disk with its info
  files (:func:`write_synthetic_set`, :class:`SyntheticSet`), a one-car frame for detectors
  (:func:`synthetic_frame`) and encoded prompts (:func:`random_text_features`,
  :func:`with_new_padding`);
* :mod:`~t2r_plugin.testing.text_models`: tiny ALBERT / RoBERTa model folders
  (:func:`write_tiny_albert`, :func:`write_tiny_roberta`) and :func:`use_text_model`;
* :mod:`~t2r_plugin.testing.configs`: config loading, grid shrinking for CPU tests and
  :func:`short_run`, :func:`train_and_validate_briefly`;
* :mod:`~t2r_plugin.testing.vod_labels`: VoD label folders that exercise every rule of the
  protocol (:func:`random_label_frames`, :func:`write_label_folders`) and the official devkit
  on them (:func:`run_vod_devkit`);
* :mod:`~t2r_plugin.testing.reference`: reference implementations and checks
  (:func:`max_relative_per_offset`, :func:`single_thread`, :func:`assert_same_detections`).

Importing this package imports nothing heavy: torch, mmengine and mmdet3d are imported inside
the functions that need them.
"""

from .configs import (
    backbone_of,
    box_code_size,
    crop_point_cloud_range,
    load_config,
    model_point_features,
    point_cloud_range,
    set_pillar_size,
    short_run,
    shrink_point_cloud_range,
    train_and_validate_briefly,
    write_inheriting_config,
)
from .reference import assert_same_detections, max_relative_per_offset, single_thread
from .synthetic import (
    DEFAULT_SENSOR,
    RELEASE_INFO_DIR,
    SyntheticSet,
    random_text_features,
    synthetic_frame,
    with_new_padding,
    write_synthetic_set,
)
from .text_models import (
    TINY_TEXT_CORPUS,
    text_model_options,
    use_text_model,
    write_tiny_albert,
    write_tiny_roberta,
)
from .vod_labels import random_label_frames, run_vod_devkit, write_label_folders

__all__ = [
    'DEFAULT_SENSOR',
    'RELEASE_INFO_DIR',
    'SyntheticSet',
    'write_synthetic_set',
    'synthetic_frame',
    'random_text_features',
    'with_new_padding',
    'TINY_TEXT_CORPUS',
    'write_tiny_albert',
    'write_tiny_roberta',
    'text_model_options',
    'use_text_model',
    'load_config',
    'model_point_features',
    'point_cloud_range',
    'box_code_size',
    'write_inheriting_config',
    'backbone_of',
    'crop_point_cloud_range',
    'shrink_point_cloud_range',
    'set_pillar_size',
    'short_run',
    'train_and_validate_briefly',
    'random_label_frames',
    'write_label_folders',
    'run_vod_devkit',
    'max_relative_per_offset',
    'single_thread',
    'assert_same_detections',
]
