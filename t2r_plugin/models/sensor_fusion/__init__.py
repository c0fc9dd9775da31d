"""Sensor fusion: merging the BEV maps of several point sensors (4D radar, LiDAR) into one.

Not to be confused with ``models/text_fusion/`` (text fusion: the prompt into the BEV features).

* ``base.py``: :class:`BaseSensorFusion`, the interface (per-sensor maps, a validity mask of
  the present sensors, optional prompt features -> one map) and its checks;
* ``concat_conv.py``: :class:`ConcatConvSensorFusion` (concatenation + conv, as BEVFusion's
  ``ConvFuser``);
* ``text_routed.py``: :class:`TextRoutedSensorFusion` (softmax sensor weights per sample from
  the prompt and per BEV cell from the features).

Importing this package registers the modules in mmdet3d's ``MODELS``.
"""

from .base import BaseSensorFusion
from .concat_conv import ConcatConvSensorFusion
from .text_routed import TextRoutedSensorFusion

__all__ = ['BaseSensorFusion', 'ConcatConvSensorFusion', 'TextRoutedSensorFusion']
