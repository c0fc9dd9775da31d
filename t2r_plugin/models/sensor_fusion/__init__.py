"""Sensor fusion: one BEV map from the BEV maps of several sensors (radar + LiDAR).

A sensor-fusion module takes one BEV map per sensor, ``[(B, C_1, H, W), (B, C_2, H, W), ...]``
(the sensors' backbones already brought to one grid), and returns one ``(B, C, H, W)`` map for
the neck, text fusion and head. :class:`BaseSensorFusion` (``base.py``) gives the interface
and its input checks: a new module subclasses it in a file of this folder, registers in
mmdet3d's ``MODELS`` and implements ``fuse``; this package imports it, so that importing
:mod:`t2r_plugin.models` registers it (CONTRIBUTING.md, "A sensor-fusion module").

Text fusion (a prompt into one BEV map) is :mod:`t2r_plugin.models.text_fusion`.
"""

from .base import BaseSensorFusion, check_sensor_maps

__all__ = ['BaseSensorFusion', 'check_sensor_maps']
