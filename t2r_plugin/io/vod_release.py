"""Point files and the release layout of a Talk2Radar / View-of-Delft (KITTI-style) folder.

Every reader raises :class:`~t2r_plugin.errors.InvalidInputError` with the file name and the
problem instead of letting numpy fail deep inside. Nothing here imports torch or mmdet3d, so the
converter and the synthetic generator stay light. Label and calibration files are read and
written by :mod:`t2r_plugin.io.kitti`.

The release layout (VoD devkit, with Talk2Radar's ``prompt/`` folders): every sensor folder
(``lidar``, ``radar``, ``radar_3_scans``, ``radar_5_scans``; Talk2Radar calls the 5-scan one
``radar_5frames``) is a KITTI root of its own::

    <root>/<sensor>/ImageSets/{train,val,test}.txt   frame ids (also accepted: <root>/ImageSets/)
    <root>/<sensor>/training/                        labelled frames (train and val)
        velodyne/<id>.bin   float32, N x 7 radar (x, y, z, RCS, v_r, v_r_compensated, time)
                            or N x 4 LiDAR (x, y, z, reflectance)
        calib/<id>.txt      P0..P3 (3x4), R0_rect (3x3), Tr_velo_to_cam (3x4), Tr_imu_to_velo
        label_2/<id>.txt    KITTI label lines (15 columns, or 16 with a score)
        prompt/<id>.txt     one line of English (Talk2Radar)
        image_2/<id>.jpg    camera image (only its size is read)
    <root>/<sensor>/testing/                         test frames: the same without label_2
"""

from __future__ import annotations

import contextlib
import os
import os.path as osp
import unicodedata
from dataclasses import dataclass
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import read_text_lines

#: Point-sensor folder name -> number of float32 features per point.
SENSOR_NUM_FEATURES: Dict[str, int] = {
    'radar': 7,
    'radar_3_scans': 7,
    'radar_5frames': 7,
    'radar_5_scans': 7,
    'lidar': 4,
}
#: The sensor read when none is named: the paper's main setting (5 accumulated radar scans).
DEFAULT_SENSOR = 'radar_5frames'
#: Two names of one folder: VoD calls the 5-scan radar ``radar_5_scans``, Talk2Radar
#: ``radar_5frames``.
SENSOR_ALIASES: Dict[str, str] = {
    'radar_5frames': 'radar_5_scans',
    'radar_5_scans': 'radar_5frames',
}
#: Number of accumulated scans of each radar folder (``time`` runs 0, -1, ...).
SENSOR_NUM_SCANS: Dict[str, int] = {
    'radar': 1,
    'radar_3_scans': 3,
    'radar_5frames': 5,
    'radar_5_scans': 5,
}

RADAR_FEATURES: Tuple[str, ...] = ('x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time')
LIDAR_FEATURES: Tuple[str, ...] = ('x', 'y', 'z', 'reflectance')

#: VoD camera image (height, width) in pixels, used when ``image_2`` is absent.
VOD_IMAGE_SHAPE: Tuple[int, int] = (1216, 1936)

#: Class strings that occur in VoD / Talk2Radar / KITTI ``label_2`` files. A name outside this
#: set is treated as a typo (see ``check_class_name``).
KNOWN_CLASS_NAMES: Tuple[str, ...] = (
    'Car',
    'Pedestrian',
    'Cyclist',
    'rider',
    'bicycle',
    'bicycle_rack',
    'moped_scooter',
    'motor',
    'truck',
    'human_depiction',
    'ride_other',
    'ride_uncertain',
    'vehicle_other',
    'DontCare',
    'Van',
    'Truck',
    'Person_sitting',
    'Tram',
    'Misc',
)


def sensor_num_features(sensor: str) -> int:
    """Number of float32 features per point of a sensor folder (7 radar, 4 LiDAR)."""
    if sensor not in SENSOR_NUM_FEATURES:
        raise InvalidInputError(
            f'unknown sensor {sensor!r}; expected one of {sorted(SENSOR_NUM_FEATURES)}'
        )
    return SENSOR_NUM_FEATURES[sensor]


def default_feature_names(num_features: int) -> Tuple[str, ...]:
    """Column names of a point file with ``num_features`` columns (7 radar, 4 LiDAR)."""
    if num_features == len(RADAR_FEATURES):
        return RADAR_FEATURES
    if num_features == len(LIDAR_FEATURES):
        return LIDAR_FEATURES
    raise InvalidInputError(
        f'no default feature names for {num_features}-column points; pass feature_names '
        f'(radar files have {len(RADAR_FEATURES)}, LiDAR files {len(LIDAR_FEATURES)})'
    )


# --------------------------------------------------------------------------------------------
# points


#: The most points one frame may hold (a point file is checked from its size before it is
#: read): 5 M points are 140 MB of radar (7 floats) or 80 MB of LiDAR (4 floats) rows, far above
#: a VoD frame (radar: hundreds; LiDAR: ~100 k). ``t2r create-data --max-points`` and
#: ``t2r infer --max-points`` (or :func:`point_limit`) raise it.
DEFAULT_MAX_POINTS = 5_000_000
_MAX_POINTS = [DEFAULT_MAX_POINTS]


@contextlib.contextmanager
def point_limit(max_points: Optional[int]) -> Iterator[None]:
    """Use ``max_points`` as the cap on points per frame within the block (None: unchanged)."""
    if max_points is None:
        yield
        return
    if isinstance(max_points, bool) or not isinstance(max_points, int) or max_points < 1:
        raise InvalidInputError(f'--max-points must be a positive integer, got {max_points!r}')
    saved = _MAX_POINTS[0]
    _MAX_POINTS[0] = max_points
    try:
        yield
    finally:
        _MAX_POINTS[0] = saved


def max_points() -> int:
    """The cap on points per frame now in force (:data:`DEFAULT_MAX_POINTS` unless raised)."""
    return _MAX_POINTS[0]


def check_point_count(count: int, source: str) -> None:
    """Refuse a frame of more than :func:`max_points` points, naming the option that raises it."""
    if count > _MAX_POINTS[0]:
        raise InvalidInputError(
            f'{source}: {count} points, more than the {_MAX_POINTS[0]} points per frame allowed '
            f'(pass --max-points N to raise the cap)'
        )


def point_file_size(path: str, num_features: int) -> int:
    """Check a point file from its size, before reading it; returns its number of points.

    The one check of ``t2r create-data``, ``t2r infer --points``, the dataset's point reading
    and ``t2r stats``: the file exists and is a regular file (not a FIFO or a device), its
    size is a whole number of rows, and it holds at most :func:`max_points` points.

    Raises:
        InvalidInputError: Naming the file and the problem.
    """
    if not osp.isfile(path):
        raise InvalidInputError(
            f'{path}: point file not found'
            + ('' if not osp.lexists(path) else ' (a folder, FIFO or device is not a point file)')
        )
    size = osp.getsize(path)
    row_bytes = 4 * num_features
    if size % row_bytes != 0:
        raise InvalidInputError(
            f'{path}: size {size} bytes is not a multiple of {num_features} features x 4 '
            f'bytes ({row_bytes}); wrong sensor or truncated file'
        )
    check_point_count(size // row_bytes, path)
    return size // row_bytes


def points_from_bytes(
    buf: bytes, num_features: int, path: str, allow_empty: bool = False, nonfinite: str = 'error'
) -> Tuple[np.ndarray, int]:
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
        raise InvalidInputError(
            f'{path}: size {len(buf)} bytes is not a multiple of {num_features} features x 4 '
            f'bytes ({row_bytes}); wrong sensor or truncated file'
        )
    points = np.frombuffer(buf, dtype=np.float32).reshape(-1, num_features)
    if points.shape[0] == 0 and not allow_empty:
        raise InvalidInputError(f'{path}: empty point cloud (0 points)')
    finite = np.isfinite(points).all(axis=1)
    num_bad = int((~finite).sum())
    if num_bad:
        if nonfinite == 'error':
            raise InvalidInputError(
                f'{path}: {num_bad} of {points.shape[0]} points hold NaN or inf values'
            )
        points = points[finite]
        if points.shape[0] == 0 and not allow_empty:
            raise InvalidInputError(
                f'{path}: no finite points left after dropping {num_bad} NaN/inf rows'
            )
    return np.ascontiguousarray(points), num_bad


def read_points(
    path: str, num_features: int, allow_empty: bool = False, nonfinite: str = 'error'
) -> np.ndarray:
    """Read a ``velodyne/<id>.bin`` file.

    Returns:
        Array of shape (N, num_features), float32.
    """
    point_file_size(path, num_features)  # before reading: a huge or sparse file is refused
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
        full: Also decode it and check for NaN/inf and emptiness, and that it reads as points
            of the sensor (:func:`~t2r_plugin.datasets.point_checks.check_point_layout`:
            a LiDAR file in a radar folder); else only the size.
    """
    count = point_file_size(path, num_features)
    if full:
        from t2r_plugin.datasets.point_checks import check_point_layout

        points = read_points(path, num_features)
        names = (
            default_feature_names(num_features)
            if num_features in (len(RADAR_FEATURES), len(LIDAR_FEATURES))
            else ('x', 'y', 'z') + tuple(f'f{i}' for i in range(3, num_features))
        )
        check_point_layout(points, names, path)
        return points.shape[0]
    if count == 0:
        raise InvalidInputError(f'{path}: empty point cloud (0 points)')
    return count


# --------------------------------------------------------------------------------------------
# class names, prompts, images, splits


def check_class_name(name: str, source: str, extra_names: Sequence[str] = ()) -> None:
    """Raise when ``name`` is not a VoD/KITTI class string (a typo or a foreign label set)."""
    if name not in KNOWN_CLASS_NAMES and name not in extra_names:
        raise InvalidInputError(
            f'{source}: unknown class name {name!r}; known VoD/KITTI names are '
            f'{", ".join(KNOWN_CLASS_NAMES)} (pass unknown_classes="ignore" to keep it as an '
            f'ignored instance)'
        )


def clean_prompt(text: str, source: str) -> str:
    """A prompt's text with its whitespace collapsed, checked for what tokenizers choke on.

    Byte-order marks (U+FEFF, often left by editors at the start of a file) are removed; a NUL
    or another control character (other than whitespace) or a lone surrogate (text that is
    not valid Unicode) is refused.

    Args:
        text: The raw prompt.
        source: ``file:line`` (or a manifest ``file:line``) for the error message.

    Raises:
        InvalidInputError: NUL or other control characters, lone surrogates, or an empty
            prompt.
    """
    if '\x00' in text:
        raise InvalidInputError(
            f'{source}: NUL character in the prompt (column {text.index(chr(0)) + 1})'
        )
    for column, char in enumerate(text, 1):  # as the inferencer refuses them at run time
        if unicodedata.category(char) == 'Cc' and not char.isspace():
            raise InvalidInputError(
                f'{source}: control character U+{ord(char):04X} in the prompt (column {column})'
            )
    try:
        text.encode('utf-8')
    except UnicodeEncodeError as err:
        raise InvalidInputError(
            f'{source}: the prompt is not valid Unicode (lone surrogate at column {err.start + 1})'
        ) from None
    text = ' '.join(text.replace('\ufeff', ' ').split())
    if not text:
        raise InvalidInputError(f'{source}: empty prompt')
    return text


def read_prompt(path: str) -> str:
    """Read a ``prompt/<id>.txt`` file (UTF-8); several lines are joined with spaces.

    See :func:`clean_prompt` for byte-order marks, NUL characters and whitespace.
    """
    parts = []
    for lineno, line in enumerate(read_text_lines(path, 'prompt'), 1):
        if line.replace('\ufeff', '').strip() or '\x00' in line:
            parts.append(clean_prompt(line, f'{path}:{lineno}'))
    if not parts:
        raise InvalidInputError(f'{path}: empty prompt file')
    return ' '.join(parts)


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
        raise InvalidInputError(f'{path}: cannot read image size ({err})') from None
    return int(height), int(width)


def read_split(path: str) -> List[str]:
    """Frame ids of an ``ImageSets/<split>.txt`` file, in order (repeats kept), without blanks."""
    ids = [line.strip() for line in read_text_lines(path, 'split') if line.strip()]
    for lineno, frame_id in enumerate(ids, 1):
        if not frame_id.replace('_', '').isalnum():
            raise InvalidInputError(f'{path}: bad frame id {frame_id!r} (entry {lineno})')
    return ids


# --------------------------------------------------------------------------------------------
# the release layout

#: Folder of a sensor folder that holds the frames of each split: VoD's test labels are not
#: public, so the test frames sit apart, under ``testing/`` without ``label_2``.
SPLIT_PARTS: Dict[str, str] = {'train': 'training', 'val': 'training', 'test': 'testing'}
#: The per-frame folders of a ``training/`` or ``testing/`` folder (``testing/`` has no
#: ``label_2``).
FRAME_FOLDERS: Tuple[str, ...] = ('velodyne', 'calib', 'label_2', 'prompt', 'image_2')


def same_sensor(folder_name: str, sensor: str) -> bool:
    """Whether a folder called ``folder_name`` holds ``sensor``'s points (aliases count)."""
    return folder_name == sensor or SENSOR_ALIASES.get(folder_name) == sensor


@dataclass(frozen=True)
class SensorFolder:
    """One sensor folder of the release (a KITTI root: ImageSets, training, testing).

    Attributes:
        root: The dataset root, the folder that holds the sensor folders. Info files store
            paths relative to it, and it is the configs' ``data_root``.
        sensor: The sensor (decides the point width: 7 radar, 4 LiDAR).
        path: The sensor folder, ``<root>/<name>``.
    """

    root: str
    sensor: str
    path: str

    @property
    def name(self) -> str:
        """The folder's name (``radar_5frames``, or its VoD alias ``radar_5_scans``, ...)."""
        return osp.basename(self.path)

    def frame_dirs(self, part: str = 'training') -> Dict[str, str]:
        """``{kind: folder}`` of :data:`FRAME_FOLDERS` under ``training/`` or ``testing/``."""
        if part not in ('training', 'testing'):
            raise ValueError(f"part must be 'training' or 'testing', got {part!r}")
        return {kind: osp.join(self.path, part, kind) for kind in FRAME_FOLDERS}

    def split_files(self, split: str) -> Tuple[str, str]:
        """Where a split file may be, in order of preference.

        The sensor folder's ``ImageSets/`` (the release's place), then the dataset root's.
        """
        return (
            osp.join(self.path, 'ImageSets', f'{split}.txt'),
            osp.join(self.root, 'ImageSets', f'{split}.txt'),
        )


def find_sensor_folder(root: str, sensor: Optional[str] = None) -> SensorFolder:
    """Locate a sensor folder: ``root`` is the dataset root or the sensor folder itself.

    Args:
        root: The dataset root (holding ``<sensor>/``) or a sensor folder (holding
            ``training/`` or ``testing/``).
        sensor: The sensor; None takes it from the name of a sensor folder given as ``root``,
            else :data:`DEFAULT_SENSOR`. ``radar_5frames`` and ``radar_5_scans`` name the same
            folder (the other name is used when only it exists).

    Raises:
        InvalidInputError: Naming the places looked at: no such folder, an unknown sensor,
            a sensor folder whose name says another sensor, or a root without the sensor.
    """
    if sensor is not None:
        sensor_num_features(sensor)
    if not osp.exists(root):
        raise InvalidInputError(f'{root}: dataset root not found')
    if not osp.isdir(root):
        raise InvalidInputError(
            f'{root}: not a folder (expected the dataset root or a sensor folder)'
        )
    root = osp.normpath(root)
    wanted = sensor or DEFAULT_SENSOR
    for name in (wanted, SENSOR_ALIASES.get(wanted)):
        if name and osp.isdir(osp.join(root, name)):
            folder = SensorFolder(root, wanted, osp.join(root, name))
            _check_parts(folder)
            return folder
    if any(osp.isdir(osp.join(root, part)) for part in ('training', 'testing')):
        name = osp.basename(osp.abspath(root))
        known = name in SENSOR_NUM_FEATURES
        if sensor is None:
            if not known:
                raise InvalidInputError(
                    f'{root}: a sensor folder named {name!r}, which names no sensor; pass the '
                    f'sensor (one of {sorted(SENSOR_NUM_FEATURES)})'
                )
            sensor = name
        elif known and not same_sensor(name, sensor):
            raise InvalidInputError(
                f'{root}: this is the {name!r} sensor folder, but the sensor given is '
                f'{sensor!r} (its points have another width); pass --sensor {name}'
            )
        return SensorFolder(osp.dirname(osp.abspath(root)), sensor, root)
    looked = [osp.join(root, wanted)] + (
        [osp.join(root, SENSOR_ALIASES[wanted])] if wanted in SENSOR_ALIASES else []
    )
    present = sorted(n for n in SENSOR_NUM_FEATURES if osp.isdir(osp.join(root, n)))
    hint = (
        f'; it has the sensor folder(s) {", ".join(present)}: pass --sensor'
        if present
        else '; expected the dataset root (holding lidar/, radar_5frames/, ...) or a sensor '
        'folder (holding training/, testing/)'
    )
    raise InvalidInputError(
        f'{root}: no {wanted!r} sensor folder (looked for {" and ".join(looked)}, and for '
        f'training/ or testing/ in {root}){hint}'
    )


def _check_parts(folder: SensorFolder) -> None:
    if not any(osp.isdir(osp.join(folder.path, part)) for part in ('training', 'testing')):
        raise InvalidInputError(
            f'{folder.path}: sensor folder without training/ or testing/ (not a VoD sensor folder)'
        )


def sensor_dirs(root: str, sensor: str, part: str = 'training') -> Dict[str, str]:
    """The :data:`FRAME_FOLDERS` of ``<root>/<sensor>/<part>`` (absolute if root is)."""
    return SensorFolder(root, sensor, osp.join(root, sensor)).frame_dirs(part)


def relpath(path: str, root: str) -> str:
    """``path`` relative to ``root`` with forward slashes (info files store these)."""
    return osp.relpath(path, root).replace(os.sep, '/')
