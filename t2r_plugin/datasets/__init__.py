"""t2r_plugin.datasets: Talk2Radar files, info conversion, dataset, transforms, synthetic data.

Importing this package registers ``Talk2RadarDataset`` (DATASETS) and the transforms
``LoadTalk2RadarPoints``, ``PromptAwareRandomFlip3D`` and ``PromptAwareGlobalRotScaleTrans``
(TRANSFORMS) in mmdet3d's registries.
"""
from .converter import convert_split, create_info_files, read_manifest
from .errors import Talk2RadarDataError
from .prompts import (GroundingQuery, ObjectKinematics, constrains_depth, constrains_position,
                      constrains_speed, infer_prompt_tags, parse_query, prompt_constraints,
                      rescale_lengths, swap_sides)
from .synthetic import generate_dataset, synthesize_frame
from .talk2radar import Talk2RadarDataset
from .transforms import (LoadTalk2RadarPoints, PromptAwareGlobalRotScaleTrans,
                         PromptAwareRandomFlip3D)

__all__ = [
    'Talk2RadarDataError', 'Talk2RadarDataset', 'LoadTalk2RadarPoints',
    'PromptAwareRandomFlip3D', 'PromptAwareGlobalRotScaleTrans', 'create_info_files',
    'convert_split', 'read_manifest', 'generate_dataset', 'synthesize_frame',
    'infer_prompt_tags', 'swap_sides', 'rescale_lengths', 'prompt_constraints',
    'constrains_depth', 'constrains_speed', 'constrains_position', 'GroundingQuery',
    'ObjectKinematics', 'parse_query'
]
