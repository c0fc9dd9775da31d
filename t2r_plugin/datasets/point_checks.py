"""Does a point array read as the sensor's points? A plausibility check of the point width.

A ``.bin`` file carries no header: its width (7 floats for radar, 4 for LiDAR) comes from the
sensor or the config, and a file whose byte size is a multiple of both widths (a 4-float LiDAR
file of 7k points is also a multiple of 28 bytes) decodes either way. Read with the wrong width,
every column holds a mix of the real ones, which the detector turns into confident nonsense.
Two properties of real scans expose it:

- **coordinates within the sensor's reach**: VoD's radar sees up to about 100 m and its LiDAR
  about 120 m, both mounted near the ground; a misread file puts reflectances, velocities and
  other coordinates into x, y, z, with values beyond :data:`MAX_RANGE_M` / :data:`MAX_HEIGHT_M`
  for a share of the points;
- **the radar time column as VoD writes it**: accumulated scans carry the scan index, 0 for the
  current scan and -1, -2, ... for earlier ones (at most :data:`MAX_SCANS` scans), an exact
  integer in float32. A misread file fills the column with coordinates.

:func:`check_point_layout` raises when more than :data:`TOLERATED_FRACTION` of the points fail
either test (tolerating a few odd returns), naming the file. It runs in the converter's point
check, in ``LoadTalk2RadarPoints`` and in the inferencer. Light: numpy only.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from t2r_plugin.errors import InvalidInputError

#: Horizontal reach (|x|, |y|) beyond any VoD sensor, in metres.
MAX_RANGE_M = 300.0
#: Height (|z|) beyond any ground-vehicle sensor's view, in metres.
MAX_HEIGHT_M = 50.0
#: Most accumulated radar scans a time column may index (VoD ships 1, 3 and 5).
MAX_SCANS = 10
#: Share of the points allowed to fail a test before the file is refused.
TOLERATED_FRACTION = 0.02
#: How far a time value may be from an integer scan index (float32 holds them exactly).
TIME_TOLERANCE = 1e-3


def _column(names: Sequence[str], name: str) -> Optional[int]:
    lower = [n.lower() for n in names]
    return lower.index(name) if name in lower else None


def check_point_layout(
    points: np.ndarray,
    feature_names: Sequence[str],
    path: str,
    tolerance: float = TOLERATED_FRACTION,
) -> None:
    """Raise when ``points`` do not look like points of a sensor with these columns.

    Args:
        points: (N, F) finite float32 points as decoded from the file (all its columns).
        feature_names: The F column names (``x``, ``y``, ``z`` first; a ``time`` column is
            checked as the radar scan index).
        path: The file, for the message.
        tolerance: Share of points allowed to fail a test.

    Raises:
        InvalidInputError: Naming the file, the share of implausible points and the likely
            cause (a file of another sensor, or the wrong ``num_pts_feats``).
    """
    n = len(points)
    if n == 0:
        return
    width = points.shape[1]
    problems = []
    cols = [_column(feature_names, c) for c in ('x', 'y', 'z')]
    if None not in cols:
        x, y, z = (points[:, c] for c in cols)
        far = (np.abs(x) > MAX_RANGE_M) | (np.abs(y) > MAX_RANGE_M) | (np.abs(z) > MAX_HEIGHT_M)
        if far.mean() > tolerance:
            problems.append(
                f'{far.mean():.0%} of the points lie beyond {MAX_RANGE_M:g} m or '
                f'{MAX_HEIGHT_M:g} m in height'
            )
    t_col = _column(feature_names, 'time')
    if t_col is not None:
        t = points[:, t_col].astype(np.float64)
        off = (np.abs(t - np.round(t)) > TIME_TOLERANCE) | (t > TIME_TOLERANCE)
        off |= t < -(MAX_SCANS - 1) - TIME_TOLERANCE
        if off.mean() > tolerance:
            problems.append(
                f'{off.mean():.0%} have a time value other than a scan index 0, -1, ..., '
                f'-{MAX_SCANS - 1}'
            )
    if problems:
        raise InvalidInputError(
            f'{path}: does not read as {width}-feature points ({", ".join(feature_names)}): '
            f'{"; ".join(problems)}. A file of another sensor (e.g. 4-feature LiDAR read as '
            f'7-feature radar) or a wrong num_pts_feats / sensor setting?'
        )
