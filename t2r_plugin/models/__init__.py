"""T-RadarNet models: text encoders, text/point fusion, necks and text-conditioned detectors.

Importing this package registers everything in mmdet3d's ``MODELS`` (``DCNTorch`` /
``DCNv2Torch`` / ``DCNAuto`` / ``DCNv2Auto`` in mmengine's root ``MODELS``, where mmcv's conv
layers live). Custom detectors
import the building blocks from here, e.g. ``from t2r_plugin.models import GatedGraphFusion``.

Layout, from the bottom up: ``layers/`` (deformable-sampling operators, DCN conv layers),
``text_encoders.py``, ``text_fusion/`` (a prompt into a BEV map: GGF, the HDP / MHCA
baselines and PGF), ``sensor_fusion/`` (the BEV maps of several sensors into one), ``necks/``
(Deformable FPN, ASPP, CSP-FPN on one upsample-and-concat base), ``heads/`` (CenterPoint head
without velocity),
``data_preprocessors/`` (several point sensors) and ``detectors/``. T-RadarNet's data flow
through these files is stated in
:mod:`t2r_plugin.models.detectors.text_conditioned`.
"""

from .data_preprocessors import MultiSensorDataPreprocessor
from .detectors import (
    MultiSensorMixin,
    TextConditionedMixin,
    build_multi_sensor_detector,
    build_text_conditioned_detector,
    multi_sensor_class,
    text_conditioned_class,
)
from .heads import CenterHeadNoVelocity
from .layers import DCNAuto, DCNTorch, DCNv2Auto, DCNv2Torch
from .necks import CSPFPN, ASPPNeck, DeformableFPN
from .sensor_fusion import BaseSensorFusion, ConcatConvSensorFusion, TextRoutedSensorFusion
from .text_encoders import (
    BiGRUTextEncoder,
    HFTextEncoder,
    TextFeatures,
    masked_max_pool,
    masked_mean_pool,
    resolve_text_model,
)
from .text_fusion import (
    BaseFusion,
    CrossAttentionFusion,
    GatedGraphFusion,
    HadamardFusion,
    MultiStageFusion,
    PlaceGatedFusion,
    max_relative_aggregate,
)

__all__ = [
    'HFTextEncoder',
    'BiGRUTextEncoder',
    'TextFeatures',
    'masked_max_pool',
    'masked_mean_pool',
    'resolve_text_model',
    'max_relative_aggregate',
    'GatedGraphFusion',
    'MultiStageFusion',
    'HadamardFusion',
    'CrossAttentionFusion',
    'PlaceGatedFusion',
    'PlaceGatedFusion',
    'BaseFusion',
    'DeformableFPN',
    'ASPPNeck',
    'CSPFPN',
    'CenterHeadNoVelocity',
    'DCNTorch',
    'DCNv2Torch',
    'DCNAuto',
    'DCNv2Auto',
    'BaseSensorFusion',
    'ConcatConvSensorFusion',
    'TextRoutedSensorFusion',
    'MultiSensorDataPreprocessor',
    'MultiSensorMixin',
    'build_multi_sensor_detector',
    'multi_sensor_class',
    'TextConditionedMixin',
    'build_text_conditioned_detector',
    'text_conditioned_class',
]
