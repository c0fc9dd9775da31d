"""Necks: T-RadarNet's Deformable FPN, its DCNv3 op and the ablation necks.

Importing this package registers ``DCNv3``, ``DCNv3Block``,
``DeformableFPN``, ``ASPPNeck`` and ``CSPFPN`` in mmdet3d's ``MODELS``.
"""
from .ablation_necks import ASPPBlock, ASPPNeck, CSPFPN
from .dcnv3 import (DCNv3, DCNv3Block, dcnv3_core, dcnv3_core_mmcv,
                    deform_sample, mmcv_dcn_available,
                    modulated_deform_conv2d_pytorch)
from .deformable_fpn import DeformableFPN
from .upsample_concat import UpsampleConcat, check_stage_inputs

__all__ = [
    'DCNv3', 'DCNv3Block', 'dcnv3_core', 'dcnv3_core_mmcv', 'deform_sample',
    'mmcv_dcn_available', 'modulated_deform_conv2d_pytorch', 'DeformableFPN',
    'ASPPBlock', 'ASPPNeck', 'CSPFPN', 'UpsampleConcat', 'check_stage_inputs'
]
