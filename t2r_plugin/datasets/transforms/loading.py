"""``LoadTalk2RadarPoints``: the validating point loader of every Talk2Radar / VoD pipeline."""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import numpy as np
from mmcv.transforms import BaseTransform
from mmdet3d.registry import TRANSFORMS
from mmdet3d.structures.points import get_points_type

from t2r_plugin.datasets.point_checks import check_point_layout
from t2r_plugin.errors import INFERENCE_HINT, InvalidInputError
from t2r_plugin.io.vod_release import default_feature_names, points_from_bytes


@TRANSFORMS.register_module()
class LoadTalk2RadarPoints(BaseTransform):
    """Load a radar / LiDAR ``.bin`` file, validate it and keep the named features.

    Required keys: ``lidar_points`` (``lidar_path``, ``num_pts_feats``). Added keys:
    ``points`` (:class:`LiDARPoints`, (N, len(use_features))), ``point_feature_names``,
    ``num_dropped_points``.

    Args:
        use_features: Features to keep, in order, by name (case-insensitive), e.g.
            ``['x', 'y', 'z', 'RCS', 'v_r_compensated', 'time']``. Must start with x, y, z.
            None keeps all.
        feature_names: Column names of the file; None uses the defaults for its column count
            (7: x, y, z, RCS, v_r, v_r_compensated, time; 4: x, y, z, reflectance).
        coord_type: Point type (``'LIDAR'`` for the point-sensor frame).
        nonfinite: ``'error'`` (default) rejects files with NaN/inf values; ``'drop'`` removes
            those points and records their count in ``num_dropped_points``.
        allow_empty: Accept a cloud without points (else an error).
        check_layout: Refuse a file that does not read as points of these columns
            (:func:`~t2r_plugin.datasets.point_checks.check_point_layout`: coordinates within
            the sensor's reach, a radar ``time`` column of scan indices), which is what a
            file of another sensor read with the wrong width looks like.
        backend_args: mmengine file backend arguments.
    """

    def __init__(
        self,
        use_features: Optional[Sequence[str]] = None,
        feature_names: Optional[Sequence[str]] = None,
        coord_type: str = 'LIDAR',
        nonfinite: str = 'error',
        allow_empty: bool = False,
        check_layout: bool = True,
        backend_args: Optional[dict] = None,
    ) -> None:
        if nonfinite not in ('error', 'drop'):
            raise ValueError(f"nonfinite must be 'error' or 'drop', got {nonfinite!r}")
        if use_features is not None:
            use_features = list(use_features)
            if [f.lower() for f in use_features[:3]] != ['x', 'y', 'z']:
                raise ValueError(f'use_features must start with x, y, z, got {use_features}')
            if len({f.lower() for f in use_features}) != len(use_features):
                raise ValueError(f'use_features has duplicates: {use_features}')
        self.use_features = use_features
        self.feature_names = list(feature_names) if feature_names is not None else None
        self.coord_type = coord_type
        self.nonfinite = nonfinite
        self.allow_empty = allow_empty
        self.check_layout = check_layout
        self.backend_args = backend_args

    def _columns(self, names: Sequence[str], path: str) -> Tuple[List[int], List[str]]:
        lower = [n.lower() for n in names]
        if self.use_features is None:
            return list(range(len(names))), list(names)
        cols = []
        for feat in self.use_features:
            if feat.lower() not in lower:
                raise InvalidInputError(
                    f"{path}: feature {feat!r} not among the file's columns {list(names)}"
                )
            cols.append(lower.index(feat.lower()))
        return cols, [names[c] for c in cols]

    def transform(self, results: dict) -> dict:
        """Load, validate and select the point features (keys in the class docstring)."""
        from mmengine.fileio import get

        info = results['lidar_points']
        path = info['lidar_path']
        if self.feature_names is None and 'num_pts_feats' not in {*info, *results}:
            # not a sample of an info file (they always say it): mmdet3d's inference_detector
            raise InvalidInputError(f'{path}: no point width given; {INFERENCE_HINT}')
        num_feats = int(info.get('num_pts_feats', results.get('num_pts_feats', 0)))
        names = self.feature_names or list(default_feature_names(num_feats))
        if len(names) != num_feats:
            raise InvalidInputError(
                f'{path}: the info says {num_feats} features per point but feature_names has '
                f'{len(names)} ({names})'
            )
        try:
            buf = get(path, backend_args=self.backend_args)
        except FileNotFoundError:
            raise InvalidInputError(f'{path}: point file not found') from None
        points, dropped = points_from_bytes(buf, num_feats, path, self.allow_empty, self.nonfinite)
        if self.check_layout:
            check_point_layout(points, names, path)
        cols, kept = self._columns(names, path)
        points = np.ascontiguousarray(points[:, cols])
        points_class = get_points_type(self.coord_type)
        results['points'] = points_class(points, points_dim=points.shape[1])
        results['point_feature_names'] = kept
        results['num_dropped_points'] = dropped
        return results

    def __repr__(self) -> str:
        return (
            f'{self.__class__.__name__}(use_features={self.use_features}, '
            f'nonfinite={self.nonfinite!r}, allow_empty={self.allow_empty})'
        )
