"""T-RadarNet models: text encoders, text/point fusion, necks and text-conditioned detectors.

Importing this package registers everything in mmdet3d's ``MODELS``. Custom detectors import
the building blocks from here, e.g. ``from t2r_plugin.models import GatedGraphFusion``.
"""
from .detectors import (TextConditionedMixin, build_text_conditioned_detector,
                        text_conditioned_class)
from .fusion import (CrossAttentionFusion, GatedGraphFusion, HadamardFusion, MultiStageFusion,
                     max_relative_aggregate)
from .heads import CenterHeadNoVelocity
from .layers import DCNTorch, DCNv2Torch
from .necks import ASPPNeck, CSPFPN, DeformableFPN
from .text_encoders import (BiGRUTextEncoder, HFTextEncoder, TextFeatures, masked_max_pool,
                            masked_mean_pool, resolve_text_model)

__all__ = [
    'HFTextEncoder', 'BiGRUTextEncoder', 'TextFeatures', 'masked_max_pool', 'masked_mean_pool',
    'resolve_text_model', 'max_relative_aggregate', 'GatedGraphFusion', 'MultiStageFusion',
    'HadamardFusion', 'CrossAttentionFusion', 'DeformableFPN', 'ASPPNeck', 'CSPFPN',
    'CenterHeadNoVelocity', 'DCNTorch', 'DCNv2Torch', 'TextConditionedMixin',
    'build_text_conditioned_detector', 'text_conditioned_class'
]
