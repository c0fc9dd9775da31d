"""Read, validate and write the files of a Talk2Radar / View-of-Delft (KITTI-style) folder.

Every reader raises :class:`~t2r_plugin.datasets.errors.Talk2RadarDataError` with the file name
and the problem instead of letting numpy fail deep inside. Nothing here imports torch or
mmdet3d, so the converter and the synthetic generator stay light.

Layout (``<root>/<sensor>/training/...``)::

    velodyne/<id>.bin   float32, N x 7 radar (x, y, z, RCS, v_r, v_r_compensated, time)
                        or N x 4 LiDAR (x, y, z, reflectance)
    calib/<id>.txt      P0..P3 (3x4), R0_rect (3x3), Tr_velo_to_cam (3x4), Tr_imu_to_velo
    label_2/<id>.txt    KITTI label lines (15 columns, or 16 with a score)
    prompt/<id>.txt     one line of English
    image_2/<id>.jpg    optional
"""
from __future__ import annotations

import math
import os
import os.path as osp
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .errors import Talk2RadarDataError

#: Point-sensor folder name -> number of float32 features per point.
SENSOR_NUM_FEATURES: Dict[str, int] = {
    'radar': 7,
    'radar_3_scans': 7,
    'radar_5frames': 7,
    'radar_5_scans': 7,
    'lidar': 4,
}
#: Number of accumulated scans of each radar folder (``time`` runs 0, -1, ...).
SENSOR_NUM_SCANS: Dict[str, int] = {
    'radar': 1, 'radar_3_scans': 3, 'radar_5frames': 5, 'radar_5_scans': 5}

RADAR_FEATURES: Tuple[str, ...] = ('x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time')
LIDAR_FEATURES: Tuple[str, ...] = ('x', 'y', 'z', 'reflectance')

#: VoD camera image (height, width) in pixels, used when ``image_2`` is absent.
VOD_IMAGE_SHAPE: Tuple[int, int] = (1216, 1936)

#: Class strings that occur in VoD / Talk2Radar / KITTI ``label_2`` files. A name outside this
#: set is treated as a typo (see ``check_class_name``).
KNOWN_CLASS_NAMES: Tuple[str, ...] = (
    'Car', 'Pedestrian', 'Cyclist', 'rider', 'bicycle', 'bicycle_rack', 'moped_scooter',
    'motor', 'truck', 'human_depiction', 'ride_other', 'ride_uncertain', 'vehicle_other',
    'DontCare', 'Van', 'Truck', 'Person_sitting', 'Tram', 'Misc')

CALIB_SHAPES: Dict[str, Tuple[int, int]] = {
    'P0': (3, 4), 'P1': (3, 4), 'P2': (3, 4), 'P3': (3, 4),
    'R0_rect': (3, 3), 'Tr_velo_to_cam': (3, 4), 'Tr_imu_to_velo': (3, 4)}
REQUIRED_CALIB_KEYS: Tuple[str, ...] = ('P2', 'R0_rect', 'Tr_velo_to_cam')


def sensor_num_features(sensor: str) -> int:
    """Number of float32 features per point of a sensor folder (7 radar, 4 LiDAR)."""
    if sensor not in SENSOR_NUM_FEATURES:
        raise Talk2RadarDataError(
            f'unknown sensor {sensor!r}; expected one of {sorted(SENSOR_NUM_FEATURES)}')
    return SENSOR_NUM_FEATURES[sensor]


def default_feature_names(num_features: int) -> Tuple[str, ...]:
    """Column names of a point file with ``num_features`` columns (7 radar, 4 LiDAR)."""
    if num_features == len(RADAR_FEATURES):
        return RADAR_FEATURES
    if num_features == len(LIDAR_FEATURES):
        return LIDAR_FEATURES
    raise Talk2RadarDataError(
        f'no default feature names for {num_features}-column points; pass feature_names '
        f'(radar files have {len(RADAR_FEATURES)}, LiDAR files {len(LIDAR_FEATURES)})')


# --------------------------------------------------------------------------------------------
# points

def points_from_bytes(buf: bytes, num_features: int, path: str, allow_empty: bool = False,
                      nonfinite: str = 'error') -> Tuple[np.ndarray, int]:
    """Decode and validate a float32 point buffer.

    Args:
        buf: Raw file content.
        num_features: Columns per point (7 radar, 4 LiDAR).
        path: File name used in error messages.
        allow_empty: Accept a file with zero points (else an error).
        nonfinite: ``'error'`` (default) raises on NaN/inf values, ``'drop'`` removes the rows
            that hold them.

    Returns:
        ``(points, num_dropped)``: points of shape (N, num_features), float32, in the sensor
        frame (metres, m/s); the number of rows dropped for non-finite values.
    """
    if nonfinite not in ('error', 'drop'):
        raise ValueError(f"nonfinite must be 'error' or 'drop', got {nonfinite!r}")
    row_bytes = 4 * num_features
    if len(buf) % row_bytes != 0:
        raise Talk2RadarDataError(
            f'{path}: size {len(buf)} bytes is not a multiple of {num_features} features x 4 '
            f'bytes ({row_bytes}); wrong sensor or truncated file')
    points = np.frombuffer(buf, dtype=np.float32).reshape(-1, num_features)
    if points.shape[0] == 0 and not allow_empty:
        raise Talk2RadarDataError(f'{path}: empty point cloud (0 points)')
    finite = np.isfinite(points).all(axis=1)
    num_bad = int((~finite).sum())
    if num_bad:
        if nonfinite == 'error':
            raise Talk2RadarDataError(
                f'{path}: {num_bad} of {points.shape[0]} points hold NaN or inf values')
        points = points[finite]
        if points.shape[0] == 0 and not allow_empty:
            raise Talk2RadarDataError(
                f'{path}: no finite points left after dropping {num_bad} NaN/inf rows')
    return np.ascontiguousarray(points), num_bad


def read_points(path: str, num_features: int, allow_empty: bool = False,
                nonfinite: str = 'error') -> np.ndarray:
    """Read a ``velodyne/<id>.bin`` file.

    Returns:
        Array of shape (N, num_features), float32.
    """
    if not osp.isfile(path):
        raise Talk2RadarDataError(f'{path}: point file not found')
    with open(path, 'rb') as f:
        buf = f.read()
    points, _ = points_from_bytes(buf, num_features, path, allow_empty, nonfinite)
    return points


def write_points(path: str, points: np.ndarray) -> None:
    """Write an (N, F) array as a float32 ``.bin`` file."""
    np.ascontiguousarray(points, dtype=np.float32).tofile(path)


def check_points_file(path: str, num_features: int, full: bool = True) -> int:
    """Validate a point file without keeping it; returns its number of points.

    Args:
        path: The ``.bin`` file.
        num_features: Columns per point.
        full: Also decode it and check for NaN/inf and emptiness (else only the size).
    """
    if not osp.isfile(path):
        raise Talk2RadarDataError(f'{path}: point file not found')
    size = osp.getsize(path)
    if size % (4 * num_features) != 0:
        raise Talk2RadarDataError(
            f'{path}: size {size} bytes is not a multiple of {num_features} features x 4 '
            f'bytes ({4 * num_features}); wrong sensor or truncated file')
    if full:
        return read_points(path, num_features).shape[0]
    if size == 0:
        raise Talk2RadarDataError(f'{path}: empty point cloud (0 points)')
    return size // (4 * num_features)


# --------------------------------------------------------------------------------------------
# calibration

def read_calib(path: str) -> Dict[str, np.ndarray]:
    """Read a KITTI/VoD ``calib/<id>.txt`` file.

    Returns:
        Dict with ``P0``..``P3`` (3, 4) where present, ``P2`` (3, 4), ``R0_rect`` (3, 3),
        ``Tr_velo_to_cam`` (3, 4) (point sensor -> unrectified camera, metres), float64.
        An empty ``Tr_imu_to_velo:`` line is allowed and left out.
    """
    if not osp.isfile(path):
        raise Talk2RadarDataError(f'{path}: calibration file not found')
    calib: Dict[str, np.ndarray] = {}
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            if ':' not in line:
                raise Talk2RadarDataError(f'{path}:{lineno}: expected "KEY: values", got {line!r}')
            key, values = line.split(':', 1)
            key = key.strip()
            fields = values.split()
            if not fields:
                continue  # VoD leaves Tr_imu_to_velo empty
            try:
                nums = np.array([float(v) for v in fields], dtype=np.float64)
            except ValueError:
                raise Talk2RadarDataError(
                    f'{path}:{lineno}: {key} holds a non-numeric value') from None
            shape = CALIB_SHAPES.get(key)
            if shape is None:
                continue
            if nums.size != shape[0] * shape[1]:
                raise Talk2RadarDataError(
                    f'{path}:{lineno}: {key} has {nums.size} values, expected '
                    f'{shape[0] * shape[1]} ({shape[0]}x{shape[1]})')
            if not np.isfinite(nums).all():
                raise Talk2RadarDataError(f'{path}:{lineno}: {key} holds NaN or inf')
            calib[key] = nums.reshape(shape)
    missing = [k for k in REQUIRED_CALIB_KEYS if k not in calib]
    if missing:
        raise Talk2RadarDataError(f'{path}: calibration lacks {", ".join(missing)}')
    return calib


def _fmt(values: np.ndarray) -> str:
    return ' '.join(f'{v:.12e}' for v in np.asarray(values, dtype=np.float64).ravel())


def write_calib(path: str, P2: np.ndarray, R0_rect: np.ndarray,
                Tr_velo_to_cam: np.ndarray) -> None:
    """Write a VoD-style calibration file (P0/P1/P3 copy P2, empty ``Tr_imu_to_velo``)."""
    lines = [f'P{i}: {_fmt(P2)}' for i in range(4)]
    lines += [f'R0_rect: {_fmt(R0_rect)}', f'Tr_velo_to_cam: {_fmt(Tr_velo_to_cam)}',
              'Tr_imu_to_velo:']
    with open(path, 'w') as f:
        f.write('\n'.join(lines) + '\n')


def calib_to_matrices(calib: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """The 4x4 matrices of the info contract.

    Returns:
        ``cam2img`` (P2 with a last row [0, 0, 0, 1]), ``lidar2cam``
        (R0_rect (padded) @ Tr_velo_to_cam (padded): point sensor -> rectified camera) and
        ``lidar2img`` (cam2img @ lidar2cam), all (4, 4) float64.
    """
    cam2img = np.eye(4)
    cam2img[:3, :4] = calib['P2']
    r0 = np.eye(4)
    r0[:3, :3] = calib['R0_rect']
    tr = np.eye(4)
    tr[:3, :4] = calib['Tr_velo_to_cam']
    lidar2cam = r0 @ tr
    return dict(cam2img=cam2img, lidar2cam=lidar2cam, lidar2img=cam2img @ lidar2cam)


# --------------------------------------------------------------------------------------------
# labels

@dataclass
class KittiObject:
    """One ``label_2`` line.

    Attributes:
        name: Class string as written (``Car``, ``DontCare``, ...).
        truncated: Fraction of the object outside the image, 0..1.
        occluded: Occlusion level (VoD: 0, 1, 2).
        alpha: Observation angle (rad), ``rotation_y - atan2(x, z)``.
        bbox: Image box [x1, y1, x2, y2] (px).
        dimensions: KITTI order [h, w, l] (m).
        location: Bottom centre [x, y, z] in the rectified camera frame (m).
        rotation_y: Yaw around the camera y axis (rad).
        score: 16th column when present, else None.
    """
    name: str
    truncated: float
    occluded: int
    alpha: float
    bbox: List[float]
    dimensions: List[float]
    location: List[float]
    rotation_y: float
    score: Optional[float] = None

    @property
    def bbox_3d(self) -> List[float]:
        """Camera box ``[x, y, z, l, h, w, ry]`` (bottom centre) as in the info contract."""
        height, width, length = self.dimensions
        return [*self.location, length, height, width, self.rotation_y]


def parse_label_line(line: str, source: str) -> KittiObject:
    """Parse one KITTI label line; ``source`` (``file:line``) goes into error messages."""
    fields = line.split()
    if len(fields) not in (15, 16):
        raise Talk2RadarDataError(
            f'{source}: malformed label line with {len(fields)} columns (expected 15 or 16: '
            f'type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]): '
            f'{line.strip()!r}')
    name = fields[0]
    try:
        nums = [float(v) for v in fields[1:]]
    except ValueError:
        raise Talk2RadarDataError(
            f'{source}: malformed label line, non-numeric value in {line.strip()!r}') from None
    if not all(math.isfinite(v) for v in nums):
        raise Talk2RadarDataError(f'{source}: label line holds NaN or inf: {line.strip()!r}')
    dims = nums[7:10]
    if min(dims) < 0:
        raise Talk2RadarDataError(f'{source}: negative box size (h, w, l) = {tuple(dims)}')
    return KittiObject(
        name=name, truncated=nums[0], occluded=int(round(nums[1])), alpha=nums[2],
        bbox=nums[3:7], dimensions=dims, location=nums[10:13], rotation_y=nums[13],
        score=nums[14] if len(nums) == 15 else None)


def read_labels(path: str) -> List[KittiObject]:
    """Read a ``label_2/<id>.txt`` file (blank lines skipped; an empty file is zero objects)."""
    if not osp.isfile(path):
        raise Talk2RadarDataError(f'{path}: label file not found')
    objects = []
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            if line.strip():
                objects.append(parse_label_line(line, f'{path}:{lineno}'))
    return objects


def read_label_lines(path: str) -> List[str]:
    """The non-blank lines of a label file (for manifests that refer to lines by index)."""
    if not osp.isfile(path):
        raise Talk2RadarDataError(f'{path}: label file not found')
    with open(path) as f:
        return [line.rstrip('\n') for line in f if line.strip()]


def format_label_line(obj: KittiObject) -> str:
    """The 16-column KITTI line of ``obj`` (score 1.0 when it has none)."""
    score = 1.0 if obj.score is None else obj.score
    nums = [obj.truncated, obj.occluded, obj.alpha, *obj.bbox, *obj.dimensions,
            *obj.location, obj.rotation_y, score]
    text = [f'{nums[0]:.2f}', f'{int(nums[1])}'] + [f'{v:.4f}' for v in nums[2:]]
    return f'{obj.name} ' + ' '.join(text)


def check_class_name(name: str, source: str, extra_names: Sequence[str] = ()) -> None:
    """Raise when ``name`` is not a VoD/KITTI class string (a typo or a foreign label set)."""
    if name not in KNOWN_CLASS_NAMES and name not in extra_names:
        raise Talk2RadarDataError(
            f'{source}: unknown class name {name!r}; known VoD/KITTI names are '
            f'{", ".join(KNOWN_CLASS_NAMES)} (pass unknown_classes="ignore" to keep it as an '
            f'ignored instance)')


# --------------------------------------------------------------------------------------------
# prompts, images, splits

def read_prompt(path: str) -> str:
    """Read a ``prompt/<id>.txt`` file; several lines are joined with spaces."""
    if not osp.isfile(path):
        raise Talk2RadarDataError(f'{path}: prompt file not found')
    with open(path, encoding='utf-8') as f:
        text = ' '.join(line.strip() for line in f if line.strip())
    if not text:
        raise Talk2RadarDataError(f'{path}: empty prompt file')
    return text


def find_image(image_dir: str, frame_id: str) -> Optional[str]:
    """The ``image_2`` file of a frame (``.jpg`` or ``.png``), or None."""
    for ext in ('.jpg', '.png', '.jpeg'):
        path = osp.join(image_dir, frame_id + ext)
        if osp.isfile(path):
            return path
    return None


def read_image_shape(path: str) -> Tuple[int, int]:
    """(height, width) of an image file, read from its header only."""
    try:
        from PIL import Image
        with Image.open(path) as img:
            width, height = img.size
    except Exception as err:  # PIL raises many types for broken files
        raise Talk2RadarDataError(f'{path}: cannot read image size ({err})') from None
    return int(height), int(width)


def read_split(path: str) -> List[str]:
    """Frame ids of an ``ImageSets/<split>.txt`` file, in order, without blanks."""
    with open(path) as f:
        ids = [line.strip() for line in f if line.strip()]
    for lineno, frame_id in enumerate(ids, 1):
        if not frame_id.replace('_', '').isalnum():
            raise Talk2RadarDataError(f'{path}: bad frame id {frame_id!r} (entry {lineno})')
    return ids


def sensor_dirs(root: str, sensor: str) -> Dict[str, str]:
    """Absolute folders ``velodyne``, ``calib``, ``label_2``, ``prompt``, ``image_2``."""
    base = osp.join(root, sensor, 'training')
    return {name: osp.join(base, name)
            for name in ('velodyne', 'calib', 'label_2', 'prompt', 'image_2')}


def relpath(path: str, root: str) -> str:
    """``path`` relative to ``root`` with forward slashes (info files store these)."""
    return osp.relpath(path, root).replace(os.sep, '/')
