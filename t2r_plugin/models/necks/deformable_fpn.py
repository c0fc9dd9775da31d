"""Deformable FPN of T-RadarNet (paper section "Deformable FPN")."""
from typing import List, Optional, Sequence, Union

from mmengine.model import BaseModule, ModuleList
from torch import Tensor

from mmdet3d.registry import MODELS
from .dcnv3 import DCNv3Block
from .upsample_concat import UpsampleConcat, check_stage_inputs

_SECOND_INIT = [
    dict(type='Kaiming', layer='ConvTranspose2d'),
    dict(type='Constant', layer='NaiveSyncBatchNorm2d', val=1.0)
]


@MODELS.register_module()
class DeformableFPN(BaseModule):
    """A DCNv3-style block per stage, transposed-conv upsampling to the
    stage-1 resolution, concatenation (``3C`` for three stages of ``C``).

    Drop-in for mmdet3d's ``SECONDFPN`` (same constructor and I/O).

    Args:
        in_channels (list[int]): Channels of the backbone stages.
        out_channels (list[int]): Channels each stage contributes.
        upsample_strides (list[float]): Upsampling factor of each stage.
        dcn_groups (int | list[int], optional): DCNv3 groups per stage;
            defaults to ``C // 16`` (16 channels a group, as InternImage).
        dcn_kernel_size (int): DCNv3 kernel size. Defaults to 3.
        dcn_cfg (dict, optional): Further :class:`DCNv3` arguments
            (``offset_scale``, ``modulation``, ``impl`` ...).
        norm_cfg (dict): Norm config of the blocks and deblocks.
        upsample_cfg (dict): Transposed-conv config.
        conv_cfg (dict): Conv config for upsample strides below 1.
        init_cfg (dict | list[dict], optional): As ``SECONDFPN``'s.

    Shapes:
        forward(list of ``B x Ci x Hi x Wi``) -> ``[B x sum(out) x H1 x W1]``
        (``H1 = Hi * upsample_strides[i]``).
    """

    def __init__(self,
                 in_channels: Sequence[int] = (64, 128, 256),
                 out_channels: Sequence[int] = (128, 128, 128),
                 upsample_strides: Sequence[float] = (1, 2, 4),
                 dcn_groups: Optional[Union[int, Sequence[int]]] = None,
                 dcn_kernel_size: int = 3,
                 dcn_cfg: Optional[dict] = None,
                 norm_cfg: dict = dict(type='BN', eps=1e-3, momentum=0.01),
                 upsample_cfg: dict = dict(type='deconv', bias=False),
                 conv_cfg: dict = dict(type='Conv2d', bias=False),
                 init_cfg=_SECOND_INIT) -> None:
        super().__init__(init_cfg=init_cfg)
        self.in_channels = list(in_channels)
        self.out_channels = list(out_channels)
        self.upsample_strides = list(upsample_strides)
        if dcn_groups is None:
            groups = [max(1, c // 16) for c in self.in_channels]
        elif isinstance(dcn_groups, int):
            groups = [dcn_groups] * len(self.in_channels)
        else:
            groups = list(dcn_groups)
        if len(groups) != len(self.in_channels):
            raise ValueError(f'DeformableFPN: dcn_groups {groups} must give '
                             f'one value per stage ({len(self.in_channels)})')
        self.blocks = ModuleList([
            DCNv3Block(c, g, dcn_kernel_size, norm_cfg, dcn_cfg)
            for c, g in zip(self.in_channels, groups)
        ])
        self.upsample = UpsampleConcat(self.in_channels, self.out_channels,
                                       self.upsample_strides, norm_cfg,
                                       upsample_cfg, conv_cfg)

    def forward(self, x: Sequence[Tensor]) -> List[Tensor]:
        """Args: x, list of ``B x Ci x Hi x Wi``.

        Returns:
            list[Tensor]: One ``B x sum(out_channels) x H1 x W1`` map.
        """
        check_stage_inputs('DeformableFPN', x, self.in_channels,
                           self.upsample_strides)
        feats = [block(f) for block, f in zip(self.blocks, x)]
        return [self.upsample(feats)]
