"""Data preprocessors: :class:`MultiSensorDataPreprocessor` (several point sensors)."""

from .multi_sensor import MultiSensorDataPreprocessor

__all__ = ['MultiSensorDataPreprocessor']
