"""CenterPoint's head for boxes without velocity (VoD / Talk2Radar, KITTI-style 7-d boxes).

mmdet3d 1.4's ``CenterHead`` predicts without a ``vel`` branch (its decoder has a KITTI
branch) but its training targets always unpack a velocity (``vx, vy = box[7:]``) and its
loss always concatenates a ``vel`` prediction. This subclass feeds both with zeros when the
ground truth has no velocity, so the velocity terms contribute exactly nothing.

It also initialises the task heads, which neither stock mmdet3d nor the Talk2Radar authors'
fork does: mmdet3d keeps them in a plain ``nn.ModuleList``, which mmengine's ``init_weights``
recursion skips, so ``SeparateHead.init_weights`` / ``DCNSeparateHead.init_weights`` (the
heatmap's ``init_bias``, -2.19 in the configs) never run there, and the last convolutions keep
PyTorch's default init. Here the heatmap bias is ``init_bias`` and each branch's last
convolution starts from N(0, ``final_conv_std`` = 1e-3) (CenterNet-style): Kaiming fan-out
init of those 1- to 3-channel convolutions gives heatmap logits with a std of ~7, a focal loss
of ~1e4 at the first step and, in short CPU runs, divergence to NaN boxes.
``init_task_heads=False`` restores the stock / authors' behaviour.
"""

from __future__ import annotations

from typing import List

import torch
from mmdet3d.models.dense_heads import CenterHead
from mmdet3d.registry import MODELS
from mmengine.structures import InstanceData


@MODELS.register_module()
class CenterHeadNoVelocity(CenterHead):
    """``CenterHead`` for datasets whose boxes have no velocity.

    Configure it as ``CenterHead`` without ``vel`` in ``common_heads``, ``code_size=7`` and
    eight ``code_weights`` (reg 2, height 1, dim 3, rot 2); two zero weights are appended for
    the velocity slots of mmdet3d's target layout.

    Args:
        final_conv_std: Std of the normal init of every task head's last convolution (bias 0,
            the heatmap's ``init_bias``); None: the task heads' own ``init_weights`` only
            (``SeparateHead``'s Kaiming init and the heatmap's ``init_bias``).
        init_task_heads: False: leave the task heads as built, exactly as stock mmdet3d's
            ``CenterHead`` and the authors' fork do (no heatmap ``init_bias``, PyTorch's default
            init of the last convolutions; ``final_conv_std`` is then unused).
        *args, **kwargs: ``CenterHead``'s arguments.
    """

    def __init__(
        self,
        *args,
        final_conv_std: float | None = 1e-3,
        init_task_heads: bool = True,
        **kwargs,
    ) -> None:
        self.final_conv_std = final_conv_std
        self.init_task_heads = bool(init_task_heads)
        if 'vel' in (kwargs.get('common_heads') or {}):
            raise ValueError(
                'CenterHeadNoVelocity: remove `vel` from common_heads (the '
                'dataset has no velocity labels), or use CenterHead'
            )
        super().__init__(*args, **kwargs)
        weights = (self.train_cfg or {}).get('code_weights')
        if weights is not None and len(weights) == 8:
            self.train_cfg['code_weights'] = list(weights) + [0.0, 0.0]

    def init_weights(self) -> None:
        """Also initialise the task heads and start their last convolutions small.

        mmdet3d keeps the task heads in a plain ``nn.ModuleList``, which mmengine's recursion
        skips, so their ``init_bias`` would never be applied. With ``init_task_heads=False``
        that is left so (stock mmdet3d's and the authors' behaviour).
        """
        super().init_weights()
        if not self.init_task_heads:
            return
        for head in self.task_heads:
            head.init_weights()
            if self.final_conv_std is None:
                continue
            for name, last in self._final_convs(head):
                conv = getattr(last, 'conv', last)  # a ConvModule or a plain conv
                torch.nn.init.normal_(conv.weight, std=self.final_conv_std)
                if conv.bias is not None:
                    torch.nn.init.constant_(conv.bias, head.init_bias if name == 'heatmap' else 0.0)

    @staticmethod
    def _final_convs(head) -> List[tuple]:
        """``(name, last layer)`` of every output branch of a task head.

        Args:
            head: A ``SeparateHead`` or a ``DCNSeparateHead`` (whose heatmap branch is
                ``cls_head`` and whose regression branches live in ``task_head``).

        Returns:
            One pair per branch, the heatmap's named ``'heatmap'``.
        """
        if hasattr(head, 'cls_head'):
            return [('heatmap', head.cls_head[-1])] + [
                (name, getattr(head.task_head, name)[-1]) for name in head.task_head.heads
            ]
        return [(name, getattr(head, name)[-1]) for name in head.heads]

    def loss_by_feat(self, preds_dicts, batch_gt_instances_3d: List[InstanceData], *args, **kwargs):
        """``CenterHead.loss_by_feat`` with zero velocity predictions and targets.

        Args:
            preds_dicts: Per task, the head's outputs (``reg`` ``(B, 2, H, W)`` ...).
            batch_gt_instances_3d: Ground truth per sample, 7-d boxes (x, y, z [m], l, w, h
                [m], yaw [rad]); a velocity of zero is appended.
            *args: ``CenterHead.loss_by_feat``'s further positional arguments.
            **kwargs: ``CenterHead.loss_by_feat``'s further keyword arguments.

        Returns:
            dict: The losses; the velocity terms are exactly zero.
        """
        for preds in preds_dicts:
            reg = preds[0]['reg']
            preds[0]['vel'] = reg.new_zeros(reg.shape[0], 2, *reg.shape[2:])
        padded = [self._with_zero_velocity(gt) for gt in batch_gt_instances_3d]
        return super().loss_by_feat(preds_dicts, padded, *args, **kwargs)

    @staticmethod
    def _with_zero_velocity(gt: InstanceData) -> InstanceData:
        boxes = gt.bboxes_3d
        if boxes.tensor.shape[1] >= 9:
            return gt
        zeros = boxes.tensor.new_zeros(boxes.tensor.shape[0], 9 - boxes.tensor.shape[1])
        out = gt.clone()
        out.bboxes_3d = type(boxes)(torch.cat([boxes.tensor, zeros], dim=1), box_dim=9)
        return out
