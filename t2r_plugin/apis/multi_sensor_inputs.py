"""The inputs of a multi-sensor model at inference: a point cloud and a calibration per sensor.

A config whose test pipeline starts with
:class:`~t2r_plugin.datasets.transforms.multi_sensor.LoadMultiSensorPoints` reads several
sensor folders of one frame. At inference each sensor's cloud is given by its folder name
(``radar_5frames``, ``lidar``; the model's own sensor names, ``radar``, are accepted too) with
that folder's KITTI calibration file, and every cloud is moved into the *frame sensor*'s frame,
the frame the model's boxes are in, exactly as ``t2r create-data --sensors`` and the loader do:
``lidar2ref`` from :func:`~t2r_plugin.datasets.multi_sensor_converter.sensor_to_reference`,
applied by :func:`~t2r_plugin.datasets.transforms.multi_sensor.to_reference_frame`.

The frame sensor is the config's ``frame_sensor`` (the ``--reference-sensor`` its data was
converted with), else the converter's default (``lidar`` when the model reads it). Its
calibration is needed whenever another sensor's cloud is given (that is the frame change),
even when its own cloud is not; every given sensor other than it needs its own calibration.

Nothing here needs a model: ``t2r infer`` checks its arguments with it before building one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from mmengine.config import Config

from t2r_plugin.errors import InvalidInputError

PointsInput = Union[str, os.PathLike, np.ndarray]
CalibInput = Union[str, os.PathLike, dict]


@dataclass
class SensorSpec:
    """What a multi-sensor config reads, from its point loader (no model built).

    Attributes:
        folders: ``{model sensor name: sensor folder}``, in the loader's order (e.g.
            ``{'radar': 'radar_5frames', 'lidar': 'lidar'}``).
        feature_names: ``{folder: column names of its files}`` (None: the defaults of its
            width).
        allow_missing: Folders the test pipeline accepts without a cloud.
        frame_sensor: The folder whose frame the model's boxes are in.
        check_layout: Whether the loader checks that a cloud reads as its sensor's.
        early_fusion: The loader gives one flagged cloud (a stock single-branch detector).
        source: The config file (for messages).
    """

    folders: Dict[str, str]
    feature_names: Dict[str, Optional[List[str]]] = field(default_factory=dict)
    allow_missing: Tuple[str, ...] = ()
    frame_sensor: str = ''
    check_layout: bool = True
    early_fusion: bool = False
    source: str = '<config>'

    @property
    def sensors(self) -> List[str]:
        """The folders, in the loader's order."""
        return list(self.folders.values())

    def folder_of(self, key: str) -> str:
        """The folder a user's sensor key names (a folder or a model sensor name).

        Raises:
            InvalidInputError: A key that is neither, naming the sensors the model reads.
        """
        if key in self.sensors:
            return key
        if key in self.folders:
            return self.folders[key]
        raise InvalidInputError(
            f'unknown sensor {key!r}: {self.source} reads {", ".join(self.sensors)}'
        )


def multi_sensor_spec(cfg: Config) -> Optional[SensorSpec]:
    """The :class:`SensorSpec` of a config, or None for a single-sensor one.

    Raises:
        InvalidInputError: A ``frame_sensor`` that is not one of the loader's folders.
    """
    from t2r_plugin.datasets.multi_sensor_converter import default_reference

    try:
        loader = dict(cfg.test_dataloader.dataset.pipeline[0])
    except (AttributeError, IndexError, KeyError, TypeError):
        return None
    if loader.get('type') != 'LoadMultiSensorPoints':
        return None
    source = cfg.filename or '<config>'
    sensors = {str(k): dict(v or {}) for k, v in dict(loader.get('sensors') or {}).items()}
    folders = {name: str(entry.get('folder', name)) for name, entry in sensors.items()}
    names = {folders[n]: entry.get('feature_names') for n, entry in sensors.items()}
    allow = loader.get('allow_missing', False)
    allow = list(folders) if allow is True else list(allow or ())
    frame = cfg.get('frame_sensor') or default_reference(list(folders.values()))
    if frame not in folders.values():
        raise InvalidInputError(
            f'{source}: frame_sensor {frame!r} is not one of its sensors '
            f'{", ".join(folders.values())}'
        )
    return SensorSpec(
        folders=folders,
        feature_names={k: list(v) if v else None for k, v in names.items()},
        allow_missing=tuple(folders[n] for n in allow if n in folders),
        frame_sensor=frame,
        check_layout=bool(loader.get('check_layout', True)),
        early_fusion=bool(loader.get('early_fusion', False)),
        source=source,
    )


def split_sensor_args(pairs: Sequence[str], option: str) -> Dict[str, str]:
    """``SENSOR=FILE`` command-line values as ``{sensor: file}``.

    Raises:
        InvalidInputError: A value without ``SENSOR=``, or a sensor named twice.
    """
    out: Dict[str, str] = {}
    for pair in pairs:
        sensor, sep, path = pair.partition('=')
        if not sep or not sensor or not path:
            raise InvalidInputError(
                f'{option} {pair!r}: this model reads several sensors; give {option} SENSOR=FILE'
            )
        if sensor in out:
            raise InvalidInputError(f'{option}: sensor {sensor!r} given twice')
        out[sensor] = path
    return out


def _by_folder(spec: SensorSpec, values: Optional[Mapping], what: str) -> Dict[str, object]:
    if values is None:
        return {}
    if not isinstance(values, Mapping):
        raise InvalidInputError(
            f'{spec.source} reads several sensors ({", ".join(spec.sensors)}): give {what} '
            f'as a dict {{sensor: file or array}}, got {type(values).__name__}'
        )
    out: Dict[str, object] = {}
    for key, value in values.items():
        folder = spec.folder_of(str(key))
        if folder in out:
            raise InvalidInputError(f'{what}: sensor {folder!r} given twice')
        out[folder] = value
    return out


@dataclass
class SensorFrame:
    """One frame of every given sensor, in the frame sensor's frame.

    Attributes:
        clouds: ``{folder: (N, F) float32}`` every given sensor's points with all its file's
            columns, x, y, z moved to the frame sensor's frame (the other columns as
            measured).
        lidar2ref: ``{folder: (4, 4)}`` the frame change applied to each.
        matrices: ``calib_to_matrices`` of the frame sensor's calibration (its ``lidar2cam``
            is the boxes' frame -> camera), or None when not given.
        missing: The model's sensors not given.
        multi_sensor: False for the one cloud of a single-sensor model (in its own frame).
    """

    clouds: Dict[str, np.ndarray]
    lidar2ref: Dict[str, np.ndarray]
    matrices: Optional[Dict[str, np.ndarray]]
    missing: List[str]
    multi_sensor: bool = True


def check_sensor_inputs(
    spec: SensorSpec, points: Mapping, calib: Optional[Mapping], needs_calibration: bool = False
) -> Tuple[Dict[str, object], Dict[str, object]]:
    """The given sensors' points and calibrations by folder, with every rule checked.

    Args:
        spec: The config's sensors.
        points: ``{sensor: file or array}`` (folder or model sensor names).
        calib: ``{sensor: calib file or read_calib dict}``, or None.
        needs_calibration: The test pipeline reads the frame's calibration (camera field of
            view): the frame sensor's calibration is needed.

    Returns:
        ``(points, calib)`` keyed by folder.

    Raises:
        InvalidInputError: An unknown sensor, no cloud at all, a missing sensor the test
            pipeline does not allow, a missing calibration (naming the sensor), a point file
            that does not exist.
    """
    points = _by_folder(spec, points, 'points')
    calib = _by_folder(spec, calib, 'calib')
    if not points:
        raise InvalidInputError(
            f'no points given: {spec.source} reads {", ".join(spec.sensors)} '
            f'(t2r infer --points SENSOR=FILE)'
        )
    for folder in spec.sensors:
        if folder not in points and folder not in spec.allow_missing:
            raise InvalidInputError(
                f'no points of sensor {folder!r}: the test pipeline of {spec.source} needs it '
                f'(its LoadMultiSensorPoints has no allow_missing for it)'
            )
    for folder, value in points.items():
        if isinstance(value, (str, os.PathLike)) and not os.path.isfile(value):
            raise InvalidInputError(f'{value}: point file of {folder} not found')
    for folder, value in calib.items():
        if isinstance(value, (str, os.PathLike)) and not os.path.isfile(value):
            raise InvalidInputError(f'{value}: calibration file of {folder} not found')
    others = [f for f in points if f != spec.frame_sensor]
    for folder in others:
        if folder not in calib:
            raise InvalidInputError(
                f'no calibration of sensor {folder!r}: its points are moved into the '
                f'{spec.frame_sensor} frame of the model with its Tr_velo_to_cam (t2r infer '
                f'--calib {folder}=FILE)'
            )
    if (others or needs_calibration) and spec.frame_sensor not in calib:
        why = (
            f'the points of {", ".join(others)} are moved into its frame, the frame of the '
            "model's boxes"
            if others
            else 'the test pipeline keeps the camera field of view'
        )
        raise InvalidInputError(
            f'no calibration of the frame sensor {spec.frame_sensor!r}: {why} (t2r infer '
            f'--calib {spec.frame_sensor}=FILE)'
        )
    return points, calib


def read_sensor_frame(
    spec: SensorSpec,
    points: Mapping,
    calib: Optional[Mapping],
    needs_calibration: bool = False,
) -> SensorFrame:
    """Read, check and move every given sensor's points into the frame sensor's frame.

    Args:
        spec: The config's sensors.
        points: ``{sensor: .bin file or (N, F) array}``.
        calib: ``{sensor: KITTI calib file or read_calib dict}``.
        needs_calibration: See :func:`check_sensor_inputs`.

    Raises:
        InvalidInputError: See :func:`check_sensor_inputs`; a cloud of the wrong width or
            that does not read as its sensor's, naming the file; a bad calibration.
    """
    from t2r_plugin.apis.inferencer import check_calib, read_sensor_points
    from t2r_plugin.datasets.multi_sensor_converter import sensor_to_reference
    from t2r_plugin.datasets.transforms.multi_sensor import to_reference_frame
    from t2r_plugin.io.kitti import calib_to_matrices

    points, calib = check_sensor_inputs(spec, points, calib, needs_calibration)
    matrices = {folder: calib_to_matrices(check_calib(value)) for folder, value in calib.items()}
    ref = matrices.get(spec.frame_sensor)
    clouds, lidar2ref = {}, {}
    for folder in spec.sensors:
        if folder not in points:
            continue
        cloud = read_sensor_points(
            points[folder],
            folder,
            spec.feature_names.get(folder),
            spec.check_layout,
            allow_empty=True,
        )
        if folder == spec.frame_sensor:
            matrix = np.eye(4)
        else:
            matrix = sensor_to_reference(matrices[folder]['lidar2cam'], ref['lidar2cam'])
        clouds[folder] = to_reference_frame(cloud, matrix)
        lidar2ref[folder] = matrix
    missing = [f for f in spec.sensors if f not in points]
    return SensorFrame(clouds, lidar2ref, ref, missing)
