"""Registration of every t2r-plugin module into mmdet3d's registries.

Importing this module registers the plugin (it runs :func:`register_all_modules`). It is the
lazy-import location that ``import t2r_plugin`` adds to mmdet3d's registries, so mmengine
imports it on the first ``get`` / ``build`` of a registry; configs may also name it directly,
``custom_imports = dict(imports=['t2r_plugin.registration'])``, to register eagerly.
"""

import importlib
from typing import Tuple

#: The modules whose import registers plugin classes: the one place listing them.
REGISTERING_MODULES: Tuple[str, ...] = (
    # DATASETS: Talk2RadarDataset, VoDDataset, Talk2CarDataset
    't2r_plugin.datasets.talk2radar_dataset',
    't2r_plugin.datasets.vod_dataset',
    't2r_plugin.datasets.talk2car_dataset',
    # TRANSFORMS: LoadTalk2RadarPoints, PromptAwareRandomFlip3D, PromptAwareGlobalRotScaleTrans,
    # CameraFOVFilter, LoadMultiSensorPoints, MultiSensorAugment, PackMultiSensorInputs (the
    # package imports each module)
    't2r_plugin.datasets.transforms',
    # DATA_SAMPLERS: FrameGroupedSampler
    't2r_plugin.datasets.samplers',
    # METRICS: Talk2RadarMetric, VoDMetric, Talk2CarMetric (the package imports each module)
    't2r_plugin.evaluation.metrics',
    # MODELS: text encoders, text and sensor fusion modules, necks, heads, detectors (the
    # package imports each of them); mmengine's root MODELS: DCNTorch, DCNv2Torch
    't2r_plugin.models',
    # VISUALIZERS: Talk2RadarVisualizer
    't2r_plugin.visualization.visualizer',
    # HOOKS: AdaptiveLoggerHook; LOG_PROCESSORS: Talk2RadarLogProcessor; mmengine's root
    # RUNNERS: Talk2RadarRunner
    't2r_plugin.engine',
)


def register_all_modules() -> None:
    """Apply :func:`t2r_plugin.compat.apply_all` and register every plugin module.

    Idempotent. The compatibility fixes come first, so they are in place before any model is
    built or any checkpoint is loaded through the registries.

    Raises:
        t2r_plugin.errors.StackMismatchError: The pinned OpenMMLab stack is missing or mismatched.
    """
    from t2r_plugin import compat

    compat.apply_all()
    for name in REGISTERING_MODULES:
        importlib.import_module(name)


register_all_modules()
