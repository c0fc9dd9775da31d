"""t2r_plugin.datasets: converters, datasets, transforms and synthetic data.

One naming rule per role: ``*_converter.py`` turns a release into info files
(``t2r create-data``), ``*_dataset.py`` reads info files (DATASETS), ``transforms/`` holds the
pipeline transforms (TRANSFORMS) and ``synthetic/`` the generators of synthetic releases
(``t2r synth``). File readers and writers live in :mod:`t2r_plugin.io`.

Light: the public names below are imported on first access (PEP 562), so that
``import t2r_plugin.datasets.vod_converter`` or ``t2r synth`` imports no torch, while
``from t2r_plugin.datasets import Talk2RadarDataset`` still works. :mod:`t2r_plugin.registration`
imports the registering modules.
"""

from typing import Dict

from t2r_plugin.lazy import lazy_attributes

_TRANSFORMS = 't2r_plugin.datasets.transforms'
_PROMPT_TAGS = 't2r_plugin.datasets.prompt_tags'

#: public name -> module that defines it
_EXPORTS: Dict[str, str] = {
    'Talk2RadarDataset': 't2r_plugin.datasets.talk2radar_dataset',
    'VoDDataset': 't2r_plugin.datasets.vod_dataset',
    'Talk2CarDataset': 't2r_plugin.datasets.talk2car_dataset',
    'CameraFOVFilter': _TRANSFORMS,
    'points_in_camera_fov': _TRANSFORMS,
    'LoadTalk2RadarPoints': _TRANSFORMS,
    'PromptAwareRandomFlip3D': _TRANSFORMS,
    'PromptAwareGlobalRotScaleTrans': _TRANSFORMS,
    'FrameGroupedSampler': 't2r_plugin.datasets.samplers',
    'create_info_files': 't2r_plugin.datasets.vod_converter',
    'convert_split': 't2r_plugin.datasets.vod_converter',
    'read_manifest': 't2r_plugin.datasets.vod_converter',
    'create_talk2car_infos': 't2r_plugin.datasets.talk2car_converter',
    'generate_dataset': 't2r_plugin.datasets.synthetic.writer',
    'write_talk2car_set': 't2r_plugin.datasets.synthetic.talk2car',
    'infer_prompt_tags': _PROMPT_TAGS,
    'swap_sides': _PROMPT_TAGS,
    'rescale_lengths': _PROMPT_TAGS,
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS)
