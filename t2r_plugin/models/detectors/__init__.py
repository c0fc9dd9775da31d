"""Detectors: text conditioning of stock mmdet3d detectors by config, and several sensors."""

from .multi_sensor import MultiSensorMixin, build_multi_sensor_detector, multi_sensor_class
from .text_conditioned import (
    TextConditionedMixin,
    build_text_conditioned_detector,
    text_conditioned_class,
)

__all__ = [
    'TextConditionedMixin',
    'build_text_conditioned_detector',
    'text_conditioned_class',
    'MultiSensorMixin',
    'build_multi_sensor_detector',
    'multi_sensor_class',
]
