"""Pipeline transforms for several point sensors of one frame (4D radar and LiDAR).

A multi-sensor sample names each sensor's cloud in ``sensors``::

    sensors = {'radar_5frames': dict(lidar_path=..., num_pts_feats=7, lidar2ref=(4, 4)),
               'lidar':         dict(lidar_path=..., num_pts_feats=4, lidar2ref=(4, 4))}

where ``lidar2ref`` maps the sensor's frame to the sample's reference frame, the frame of its
boxes and of ``images.CAM2.lidar2cam`` (in VoD: ``inv(lidar2cam_ref) @ lidar2cam_sensor``, each
``R0_rect @ Tr_velo_to_cam`` of its folder's calibration; the two frames differ by a rotation
and a translation).

* :class:`LoadMultiSensorPoints` reads every sensor's file (with
  :class:`~t2r_plugin.datasets.transforms.LoadTalk2RadarPoints`' checks), moves its x, y, z
  to the reference frame and keeps its own feature columns (radar x, y, z, RCS, v_r,
  v_r_compensated, time; LiDAR x, y, z, intensity): the model's reference sensor goes to
  ``points`` (so every stock transform and model input keeps working), every other sensor to
  ``points_<name>``. With ``early_fusion=True`` it instead gives one cloud with a flag per
  sensor, the input of a stock single-branch detector (the early-fusion baseline).
* :class:`MultiSensorAugment` runs any point / box transforms (flip, prompt-aware flip,
  rotation / scaling / translation, range filter, camera field of view) once on all sensors'
  points together, so one random draw moves every sensor and the boxes alike.
* :class:`PackMultiSensorInputs` is mmdet3d's ``Pack3DDetInputs`` that also packs the
  ``points_<name>`` inputs (the stock one raises on unknown input keys).

Radial velocities (``v_r``, ``v_r_compensated``) are scalars along the radar's line of sight:
the frame change leaves them as measured (as a rotation or flip about the sensor does).
"""

from __future__ import annotations

from typing import Dict, List, Mapping, Optional, Sequence, Union

import numpy as np
from mmcv.transforms import BaseTransform, Compose
from mmdet3d.datasets.transforms import Pack3DDetInputs
from mmdet3d.registry import TRANSFORMS
from mmdet3d.structures.points import BasePoints, get_points_type

from t2r_plugin.errors import InvalidInputError

from .loading import LoadTalk2RadarPoints

#: Results key naming, per sensor, the results key of its cloud (``points`` / ``points_<s>``).
POINT_KEYS = 'point_keys'
POINTS_PREFIX = 'points_'
#: Column of the sensor index while :class:`MultiSensorAugment` runs its transforms.
_SENSOR_COLUMN = 3


def _as_matrix(value, source: str) -> np.ndarray:
    matrix = np.asarray(value, dtype=np.float64)
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise InvalidInputError(f'{source}: lidar2ref must be a finite 4 x 4 matrix')
    if not np.allclose(matrix[3], [0, 0, 0, 1]):
        raise InvalidInputError(f'{source}: lidar2ref must be rigid (last row 0, 0, 0, 1)')
    return matrix


def to_reference_frame(points: np.ndarray, lidar2ref) -> np.ndarray:
    """A sensor's points moved to the reference frame; the feature columns stay as measured.

    Args:
        points: (N, F >= 3) float32 points in the sensor's frame (m).
        lidar2ref: (4, 4) rigid map to the reference frame
            (:func:`~t2r_plugin.datasets.multi_sensor_converter.sensor_to_reference`).

    Returns:
        (N, F) float32, a new array: x, y, z in the reference frame, the other columns copied.
    """
    matrix = np.asarray(lidar2ref, dtype=np.float64)
    out = np.array(points, dtype=np.float32, copy=True)
    out[:, :3] = out[:, :3] @ matrix[:3, :3].T.astype(np.float32) + matrix[:3, 3]
    return out


@TRANSFORMS.register_module()
class LoadMultiSensorPoints(BaseTransform):
    """Load every sensor's points of a sample in the reference frame (module docstring).

    Required keys: ``sensors`` (``{folder: dict(lidar_path, num_pts_feats, lidar2ref)}``).
    Added keys: ``points`` and ``points_<name>`` (:class:`LiDARPoints`),
    ``point_feature_names`` / ``point_feature_names_<name>``, ``point_keys``
    (``{name: results key}``), ``sensor_point_counts`` (``{name: N}``).

    Args:
        sensors: ``{name: dict(folder=..., use_features=[...], feature_names=None)}``, in
            order: ``name`` is the model's sensor name (``points_<name>``), ``folder`` the
            sample's key in ``sensors`` (default: ``name``), the rest as in
            :class:`~t2r_plugin.datasets.transforms.LoadTalk2RadarPoints`.
        points_sensor: The sensor whose cloud goes to ``points`` (the model's reference
            branch); default: the first.
        allow_missing: Sensors that may be absent from a sample (their cloud is then empty;
            they need ``use_features`` to know its columns): True for all, or names.
        early_fusion: One cloud in ``points`` instead: x, y, z, then each sensor's other
            features as ``<name>.<feature>`` (0 for the other sensors' points), then one
            ``is_<name>`` flag per sensor (1.0 / 0.0).
        coord_type: Point type of the clouds.
        nonfinite: As in ``LoadTalk2RadarPoints`` (``'error'`` or ``'drop'``).
        check_layout: As in ``LoadTalk2RadarPoints``.
        backend_args: mmengine file backend arguments.
    """

    def __init__(
        self,
        sensors: Mapping[str, dict],
        points_sensor: Optional[str] = None,
        allow_missing: Union[bool, Sequence[str]] = False,
        early_fusion: bool = False,
        coord_type: str = 'LIDAR',
        nonfinite: str = 'error',
        check_layout: bool = True,
        backend_args: Optional[dict] = None,
    ) -> None:
        sensors = {str(k): dict(v or {}) for k, v in dict(sensors).items()}
        if not sensors:
            raise ValueError('LoadMultiSensorPoints: sensors is empty')
        self.points_sensor = points_sensor or next(iter(sensors))
        if self.points_sensor not in sensors:
            raise ValueError(
                f'LoadMultiSensorPoints: points_sensor {self.points_sensor!r} is not one of '
                f'{list(sensors)}'
            )
        if allow_missing is True:
            allow_missing = list(sensors)
        self.allow_missing = set(allow_missing or ())
        unknown = self.allow_missing - set(sensors)
        if unknown:
            raise ValueError(f'LoadMultiSensorPoints: allow_missing names {sorted(unknown)}')
        self.sensors = sensors
        self.folders = {name: cfg.pop('folder', name) for name, cfg in sensors.items()}
        self.loaders: Dict[str, LoadTalk2RadarPoints] = {}
        for name, cfg in sensors.items():
            extra = set(cfg) - {'use_features', 'feature_names'}
            if extra:
                raise ValueError(f'LoadMultiSensorPoints: sensors.{name} has unknown {extra}')
            if name in self.allow_missing and not cfg.get('use_features'):
                raise ValueError(
                    f'LoadMultiSensorPoints: sensor {name!r} may be missing, so it needs '
                    f'use_features (the columns of its empty cloud)'
                )
            self.loaders[name] = LoadTalk2RadarPoints(
                use_features=cfg.get('use_features'),
                feature_names=cfg.get('feature_names'),
                coord_type=coord_type,
                nonfinite=nonfinite,
                allow_empty=True,
                check_layout=check_layout,
                backend_args=backend_args,
            )
        self.early_fusion = early_fusion
        self.coord_type = coord_type

    def _load(self, name: str, results: dict) -> tuple:
        """(points (N, F) float32 in the reference frame, feature names) of one sensor."""
        source = results.get('sample_idx', results.get('lidar_path', '?'))
        entries = results.get('sensors')
        if not isinstance(entries, Mapping):
            raise InvalidInputError(
                f'sample {source}: no sensors entry (a multi-sensor info file names each '
                f"sensor's points there)"
            )
        folder = self.folders[name]
        entry = entries.get(folder)
        if entry is None:
            if name not in self.allow_missing:
                raise InvalidInputError(
                    f'sample {source}: sensor {folder!r} is absent (it has {sorted(entries)}); '
                    f'list it in allow_missing to accept that'
                )
            names = list(self.loaders[name].use_features)
            return np.zeros((0, len(names)), dtype=np.float32), names
        loaded = self.loaders[name].transform(dict(lidar_points=dict(entry)))
        points = loaded['points'].tensor.numpy()
        if 'lidar2ref' not in entry:
            raise InvalidInputError(f'{entry.get("lidar_path", folder)}: no lidar2ref')
        matrix = _as_matrix(entry['lidar2ref'], entry.get('lidar_path', folder))
        return to_reference_frame(points, matrix), list(loaded['point_feature_names'])

    def transform(self, results: dict) -> dict:
        """Load every sensor (keys in the class docstring)."""
        clouds = {name: self._load(name, results) for name in self.sensors}
        return self.add_clouds(results, clouds)

    def add_clouds(self, results: dict, clouds: Dict[str, tuple]) -> dict:
        """Put loaded clouds into ``results`` as :meth:`transform` does.

        Args:
            results: The sample's results dict (changed in place).
            clouds: ``{name: (points (N, F) float32 in the reference frame, feature names)}``
                for every sensor of :attr:`sensors`, in their order (an absent sensor: an empty
                cloud of its ``use_features``).

        Returns:
            ``results`` with the keys of the class docstring.
        """
        points_class = get_points_type(self.coord_type)
        results['sensor_point_counts'] = {n: int(p.shape[0]) for n, (p, _) in clouds.items()}
        if self.early_fusion:
            points, names = self._merge(clouds)
            results['points'] = points_class(points, points_dim=points.shape[1])
            results['point_feature_names'] = names
            results[POINT_KEYS] = {'all': 'points'}
            return results
        keys = {}
        for name, (points, names) in clouds.items():
            key = 'points' if name == self.points_sensor else POINTS_PREFIX + name
            suffix = '' if key == 'points' else '_' + name
            results[key] = points_class(points, points_dim=points.shape[1])
            results['point_feature_names' + suffix] = names
            keys[name] = key
        results[POINT_KEYS] = keys
        return results

    def _merge(self, clouds: Dict[str, tuple]) -> tuple:
        """The early-fusion cloud: shared x, y, z, every sensor's own columns, sensor flags."""
        names = ['x', 'y', 'z']
        offsets = {}
        for name, (_, feats) in clouds.items():
            offsets[name] = len(names)
            names += [f'{name}.{f}' for f in feats[3:]]
        flags = {name: len(names) + i for i, name in enumerate(clouds)}
        names += [f'is_{name}' for name in clouds]
        rows = []
        for name, (points, feats) in clouds.items():
            out = np.zeros((points.shape[0], len(names)), dtype=np.float32)
            out[:, :3] = points[:, :3]
            out[:, offsets[name] : offsets[name] + len(feats) - 3] = points[:, 3:]
            out[:, flags[name]] = 1.0
            rows.append(out)
        return np.concatenate(rows), names

    def __repr__(self) -> str:
        return (
            f'{type(self).__name__}(sensors={list(self.sensors)}, '
            f'points_sensor={self.points_sensor!r}, early_fusion={self.early_fusion})'
        )


@TRANSFORMS.register_module()
class MultiSensorAugment(BaseTransform):
    """Run point / box transforms once on every sensor's points together.

    The clouds named by ``point_keys`` are stacked into one ``points`` cloud (x, y, z, the
    sensor index, then each sensor's own columns, zero-padded to the widest), the wrapped
    transforms run on it and the boxes as in a single-sensor pipeline (one random flip,
    rotation, scale and translation for all), and the result is split back into each
    sensor's cloud with its own columns. Without ``point_keys`` (a single-sensor sample) the
    transforms run as they are.

    Args:
        transforms: Transform configs (e.g. ``PromptAwareRandomFlip3D``,
            ``PromptAwareGlobalRotScaleTrans``, ``PointsRangeFilter``, ``CameraFOVFilter``).
            They may only move, drop or reorder points, never change their columns.
    """

    def __init__(self, transforms: List[dict]) -> None:
        self.transforms = Compose(transforms)

    def transform(self, results: dict) -> Optional[dict]:
        """Stack, transform, split (see the class docstring)."""
        keys = list(dict(results.get(POINT_KEYS) or {}).values())
        if len(keys) < 2:
            return self.transforms(results)
        clouds: List[BasePoints] = [results[k] for k in keys]
        widths = [c.tensor.shape[1] for c in clouds]
        stacked_width = 1 + max(widths)
        blocks = []
        for index, (cloud, width) in enumerate(zip(clouds, widths)):
            block = np.zeros((cloud.tensor.shape[0], stacked_width), dtype=np.float32)
            values = cloud.tensor.numpy()
            block[:, :3] = values[:, :3]
            block[:, _SENSOR_COLUMN] = index
            block[:, 4 : 4 + width - 3] = values[:, 3:]
            blocks.append(block)
        stacked = np.concatenate(blocks)
        results['points'] = type(clouds[0])(stacked, points_dim=stacked_width)
        for k in keys[1:]:
            results.pop(k)
        out = self.transforms(results)
        if out is None:
            return None
        merged = out['points'].tensor
        if merged.shape[1] != stacked_width:
            raise InvalidInputError(
                'MultiSensorAugment: a wrapped transform changed the point columns '
                f'({stacked_width} -> {merged.shape[1]}); only point / box geometry is allowed'
            )
        sensor = merged[:, _SENSOR_COLUMN].round().long()
        for index, (k, cloud, width) in enumerate(zip(keys, clouds, widths)):
            rows = merged[sensor == index]
            values = np.concatenate([rows[:, :3].numpy(), rows[:, 4 : 4 + width - 3].numpy()], 1)
            out[k] = type(cloud)(values, points_dim=width)
        return out

    def __repr__(self) -> str:
        return f'{type(self).__name__}(transforms={self.transforms})'


@TRANSFORMS.register_module()
class PackMultiSensorInputs(Pack3DDetInputs):
    """``Pack3DDetInputs`` that also packs each sensor's ``points_<name>`` as an input.

    A sensor absent from a sample must still be packed (an empty cloud, as
    :class:`LoadMultiSensorPoints` gives with ``allow_missing``): the collate function needs
    the same input keys in every sample of a batch.

    Args:
        keys: As ``Pack3DDetInputs``; ``points_<name>`` keys are inputs.
        **kwargs: ``Pack3DDetInputs``' other arguments (``meta_keys``).
    """

    def __init__(self, keys: tuple, **kwargs) -> None:
        super().__init__(keys=keys, **kwargs)
        self.INPUTS_KEYS = list(Pack3DDetInputs.INPUTS_KEYS) + [
            k for k in keys if k.startswith(POINTS_PREFIX)
        ]

    def pack_single_results(self, results: dict) -> dict:
        """Pack as mmdet3d does, with every ``points_<name>`` as a tensor input."""
        for key in self.INPUTS_KEYS:
            if key.startswith(POINTS_PREFIX):
                if key not in results:
                    raise InvalidInputError(
                        f'sample {results.get("sample_idx", "?")}: no {key} to pack (load it '
                        f'with LoadMultiSensorPoints; an absent sensor needs allow_missing)'
                    )
                if isinstance(results[key], BasePoints):
                    results[key] = results[key].tensor
        return super().pack_single_results(results)
