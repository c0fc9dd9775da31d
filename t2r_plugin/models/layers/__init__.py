"""Generic conv layers registered for ``mmcv.cnn.build_conv_layer``.

Importing this package registers ``'DCNTorch'`` and ``'DCNv2Torch'`` in
mmengine's root ``MODELS`` registry (the one mmcv's ``'DCN'``/``'DCNv2'``
live in), so every scope, mmdet3d's included, finds them.
"""
from .deform_conv import DCNTorch, DCNv2Torch, deform_conv2d_pytorch

__all__ = ['DCNTorch', 'DCNv2Torch', 'deform_conv2d_pytorch']
