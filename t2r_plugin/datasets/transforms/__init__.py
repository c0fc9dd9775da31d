"""Pipeline transforms (TRANSFORMS registry), one module per kind, as in mmdet3d.

* ``loading.py``: :class:`LoadTalk2RadarPoints`, the validating point loader;
* ``transforms_3d.py``: :class:`PromptAwareRandomFlip3D` and
  :class:`PromptAwareGlobalRotScaleTrans`, augmentation that keeps the prompt true;
* ``camera_fov.py``: :class:`CameraFOVFilter` (points and boxes in the camera's field of view)
  and :func:`points_in_camera_fov`;
* ``multi_sensor.py``: :class:`LoadMultiSensorPoints`, :class:`MultiSensorAugment` and
  :class:`PackMultiSensorInputs`, the points of several sensors in one reference frame.

Importing this package registers the seven transforms.
"""

from t2r_plugin.datasets.transforms.camera_fov import CameraFOVFilter, points_in_camera_fov

from .loading import LoadTalk2RadarPoints
from .multi_sensor import LoadMultiSensorPoints, MultiSensorAugment, PackMultiSensorInputs
from .transforms_3d import PromptAwareGlobalRotScaleTrans, PromptAwareRandomFlip3D

__all__ = [
    'LoadTalk2RadarPoints',
    'PromptAwareRandomFlip3D',
    'PromptAwareGlobalRotScaleTrans',
    'CameraFOVFilter',
    'points_in_camera_fov',
    'LoadMultiSensorPoints',
    'MultiSensorAugment',
    'PackMultiSensorInputs',
]
