"""The one reader and writer of KITTI label lines and calibration files (numpy only).

Conversion (``t2r create-data``), evaluation (``t2r eval``, ``Talk2RadarMetric``), inference
output (``kitti_lines``) and the synthetic writer all read and write KITTI text through this
module, so one set of rules holds everywhere. Errors are
:class:`~t2r_plugin.errors.InvalidInputError` naming the file and line.

Label lines (``label_2/<id>.txt``, predictions)::

    type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]

* 15 columns, or 16 with a score; in a prediction file all lines have the same width;
* every number is finite; ``occluded`` is an integer (``1.7`` is refused, never rounded);
* the sizes ``h w l`` are > 0, except the KITTI ``DontCare`` sentinel (``-1 -1 -1``; its
  location is usually ``-1000 -1000 -1000``), which is accepted as a DontCare region;
* the text is UTF-8 (a leading byte-order mark is dropped); blank lines are skipped.

Written with one precision: ``truncated`` 2 decimals, ``occluded`` an integer, the geometry
(alpha, image box, sizes, location, rotation_y) :data:`GEOMETRY_DECIMALS` decimals (0.1 mm,
0.1 px, 1e-4 rad) and the score :data:`SCORE_DECIMALS` decimals, as mmdet3d's KITTI writer does.

Calibration files (``calib/<id>.txt``): ``KEY: values`` lines with ``P0``..``P3`` (3x4),
``R0_rect`` (3x3), ``Tr_velo_to_cam`` (3x4) and ``Tr_imu_to_velo`` (3x4, may be empty, as VoD
writes it). ``P2``, ``R0_rect`` and ``Tr_velo_to_cam`` are required; a repeated key, and a
singular (e.g. all-zero) left 3x3 of ``P2`` / ``R0_rect`` / ``Tr_velo_to_cam`` are refused.

The camera geometry of image boxes (projection, near-plane and image clipping) is
:mod:`t2r_plugin.io.geometry`.
"""

from __future__ import annotations

import math
import os
import os.path as osp
from dataclasses import dataclass
from typing import Dict, Iterable, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from t2r_plugin.errors import InvalidInputError

PathLike = Union[str, os.PathLike]

#: Column names of a KITTI label line (the 16th, ``score``, only in predictions).
LABEL_COLUMNS: Tuple[str, ...] = (
    'type',
    'truncated',
    'occluded',
    'alpha',
    'x1',
    'y1',
    'x2',
    'y2',
    'h',
    'w',
    'l',
    'x',
    'y',
    'z',
    'rotation_y',
    'score',
)
#: Decimals written for alpha, the image box, sizes, location and rotation_y.
GEOMETRY_DECIMALS = 4
#: Decimals written for the score column.
SCORE_DECIMALS = 4
#: Decimals written for ``truncated`` (a fraction).
TRUNCATED_DECIMALS = 2
#: The class of KITTI's "don't care" image regions and its sentinel sizes (h, w, l).
DONTCARE = 'DontCare'
DONTCARE_SIZE = (-1.0, -1.0, -1.0)

CALIB_SHAPES: Dict[str, Tuple[int, int]] = {
    'P0': (3, 4),
    'P1': (3, 4),
    'P2': (3, 4),
    'P3': (3, 4),
    'R0_rect': (3, 3),
    'Tr_velo_to_cam': (3, 4),
    'Tr_imu_to_velo': (3, 4),
}
REQUIRED_CALIB_KEYS: Tuple[str, ...] = ('P2', 'R0_rect', 'Tr_velo_to_cam')
#: Keys whose value may be left empty (VoD writes ``Tr_imu_to_velo:`` without numbers).
OPTIONAL_EMPTY_CALIB_KEYS: Tuple[str, ...] = ('Tr_imu_to_velo',)
#: Keys whose left 3x3 must be invertible (projection, rectification, sensor rotation).
NONSINGULAR_CALIB_KEYS: Tuple[str, ...] = ('P2', 'R0_rect', 'Tr_velo_to_cam')
#: A left 3x3 whose smallest singular value is below this share of its largest is singular.
SINGULAR_RATIO = 1e-9


# --------------------------------------------------------------------------------------------
# label lines


@dataclass
class KittiObject:
    """One KITTI label line.

    Attributes:
        name: Class string as written (``Car``, ``DontCare``, ...).
        truncated: Fraction of the object outside the image, 0..1 (-1 for DontCare).
        occluded: Occlusion level (VoD: 0, 1, 2; -1 for DontCare).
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

    @property
    def is_dontcare_region(self) -> bool:
        """A DontCare row with the sentinel sizes: an image region without a 3D box."""
        return self.name == DONTCARE and tuple(self.dimensions) == DONTCARE_SIZE


def parse_label_line(line: str, source: str) -> KittiObject:
    """Parse one KITTI label line by the rules of the module docstring.

    Args:
        line: The line (whitespace-separated columns).
        source: ``file:line`` (or another place name) for error messages.

    Returns:
        The :class:`KittiObject`.

    Raises:
        InvalidInputError: Wrong column count, a non-numeric or non-finite value, a
            fractional occlusion level, or a size that is not > 0 (outside the DontCare
            sentinel).
    """
    fields = line.split()
    if len(fields) not in (15, 16):
        raise InvalidInputError(
            f'{source}: malformed KITTI label line with {len(fields)} columns, expected 15 '
            f'(16 with a score): type truncated occluded alpha x1 y1 x2 y2 h w l x y z '
            f'rotation_y [score]: {line.strip()!r}'
        )
    nums = []
    for column, text in zip(LABEL_COLUMNS[1:], fields[1:]):
        try:
            nums.append(float(text))
        except ValueError:
            raise InvalidInputError(
                f'{source}: column {column!r} is not a number: {text!r}'
            ) from None
    obj = KittiObject(
        name=fields[0],
        truncated=nums[0],
        occluded=nums[1],
        alpha=nums[2],
        bbox=nums[3:7],
        dimensions=nums[7:10],
        location=nums[10:13],
        rotation_y=nums[13],
        score=nums[14] if len(nums) == 15 else None,
    )
    check_label_values(obj, source)
    obj.occluded = int(obj.occluded)
    return obj


def check_label_values(obj: KittiObject, source: str) -> None:
    """Check the value rules of a label line (module docstring).

    For parsed lines and for objects built elsewhere (info-file instances).

    Raises:
        InvalidInputError: A non-finite value, a fractional occlusion level, or a size that
            is not > 0 outside the DontCare sentinel; ``source`` starts the message.
    """
    values = [
        obj.truncated,
        obj.occluded,
        obj.alpha,
        *obj.bbox,
        *obj.dimensions,
        *obj.location,
        obj.rotation_y,
    ] + ([] if obj.score is None else [obj.score])
    for column, value in zip(LABEL_COLUMNS[1:], values):
        if not math.isfinite(value):
            raise InvalidInputError(f'{source}: column {column!r} is {value} (NaN or inf)')
    if obj.occluded != int(obj.occluded):
        raise InvalidInputError(
            f'{source}: occlusion level must be an integer, got {obj.occluded!r}'
        )
    if min(obj.dimensions) <= 0 and not obj.is_dontcare_region:
        raise InvalidInputError(
            f'{source}: box size (h, w, l) = ({", ".join(f"{v:g}" for v in obj.dimensions)}) '
            f'must be > 0 (only {DONTCARE} rows may carry the -1 -1 -1 sentinel)'
        )


def parse_label_lines(
    lines: Iterable[str], source: str = '<lines>', prediction: bool = False
) -> List[KittiObject]:
    """Parse the lines of one label file (blank lines skipped).

    Args:
        lines: The lines.
        source: The file name; errors name ``source:line``.
        prediction: Predictions: all lines must agree on the 16th (score) column.

    Returns:
        The objects, in file order.
    """
    objects: List[KittiObject] = []
    for lineno, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        obj = parse_label_line(line, f'{source}:{lineno}')
        if prediction and objects and (obj.score is None) != (objects[0].score is None):
            raise InvalidInputError(
                f'{source}:{lineno}: prediction file mixes lines with and without the 16th '
                f'(score) column'
            )
        objects.append(obj)
    return objects


def read_text_lines(path: PathLike, what: str = 'text') -> Iterator[str]:
    """The lines of a UTF-8 text file, decoded one by one (a leading BOM is dropped).

    Raises:
        InvalidInputError: The file is missing, or a line is not UTF-8 (naming file:line).
    """
    if not osp.isfile(path):
        raise InvalidInputError(f'{path}: {what} file not found')
    with open(path, 'rb') as f:
        for lineno, raw in enumerate(f, start=1):
            try:
                line = raw.decode('utf-8-sig' if lineno == 1 else 'utf-8')
            except UnicodeDecodeError as err:
                raise InvalidInputError(
                    f'{path}:{lineno}: not UTF-8 text (byte 0x{raw[err.start]:02x} at column '
                    f'{err.start + 1})'
                ) from None
            yield line.rstrip('\r\n')


def read_label_file(path: PathLike, prediction: bool = False) -> List[KittiObject]:
    """Read a ``label_2/<id>.txt`` or prediction file (an empty file is zero objects).

    See :func:`parse_label_lines` for ``prediction`` and the module docstring for the rules.
    """
    return parse_label_lines(read_text_lines(path, 'label'), str(path), prediction)


def read_label_lines(path: PathLike) -> List[str]:
    """The non-blank lines of a label file (for manifests that refer to lines by index)."""
    return [line for line in read_text_lines(path, 'label') if line.strip()]


def format_label_line(obj: KittiObject, with_score: bool = True) -> str:
    """The KITTI line of ``obj``: 16 columns with ``with_score``, else 15.

    Raises:
        ValueError: ``with_score`` for an object without a score, or a non-finite value (the
            reader would refuse the line).
    """
    nums = [obj.alpha, *obj.bbox, *obj.dimensions, *obj.location, obj.rotation_y]
    if with_score:
        if obj.score is None:
            raise ValueError(f'{obj.name} object has no score to write')
    if not all(
        math.isfinite(v) for v in [obj.truncated, *nums] + ([obj.score] if with_score else [])
    ):
        raise ValueError(f'{obj.name} object holds NaN or inf values: {obj}')
    text = f'{obj.name} {obj.truncated:.{TRUNCATED_DECIMALS}f} {int(obj.occluded)} ' + ' '.join(
        f'{v:.{GEOMETRY_DECIMALS}f}' for v in nums
    )
    if with_score:
        text += f' {obj.score:.{SCORE_DECIMALS}f}'
    return text


def format_label_lines(objects: Sequence[KittiObject], with_score: bool = True) -> List[str]:
    """The lines of :func:`format_label_line` for each object."""
    return [format_label_line(obj, with_score) for obj in objects]


def write_label_file(
    path: PathLike, objects: Sequence[KittiObject], with_score: bool = True
) -> None:
    """Write a label file (an empty file for no objects); see :func:`format_label_line`."""
    text = ''.join(line + '\n' for line in format_label_lines(objects, with_score))
    with open(path, 'w', encoding='utf-8') as f:
        f.write(text)


# --------------------------------------------------------------------------------------------
# calibration


def read_calib(path: PathLike) -> Dict[str, np.ndarray]:
    """Read a KITTI/VoD ``calib/<id>.txt`` file by the rules of the module docstring.

    Returns:
        Dict with ``P0``..``P3`` (3, 4) where present, ``P2`` (3, 4), ``R0_rect`` (3, 3),
        ``Tr_velo_to_cam`` (3, 4) (point sensor -> unrectified camera, metres) and
        ``Tr_imu_to_velo`` when it has values, float64.

    Raises:
        InvalidInputError: Naming file and line: a line that is not ``KEY: values``, a
            repeated key, a non-numeric or non-finite value, a wrong number of values, an empty
            required matrix, a singular P2 / R0_rect / Tr_velo_to_cam; or a missing key.
    """
    calib: Dict[str, np.ndarray] = {}
    seen: Dict[str, int] = {}
    for lineno, line in enumerate(read_text_lines(path, 'calibration'), start=1):
        line = line.strip()
        if not line:
            continue
        source = f'{path}:{lineno}'
        if ':' not in line:
            raise InvalidInputError(f'{source}: expected "KEY: values", got {line!r}')
        key, values = line.split(':', 1)
        key = key.strip()
        if key in seen:
            raise InvalidInputError(f'{source}: {key} is given twice (first on line {seen[key]})')
        seen[key] = lineno
        shape = CALIB_SHAPES.get(key)
        fields = values.split()
        if shape is None:
            continue  # keys outside KITTI's set carry nothing we use
        if not fields:
            if key in OPTIONAL_EMPTY_CALIB_KEYS:
                continue
            raise InvalidInputError(f'{source}: {key} has no values')
        try:
            nums = np.array([float(v) for v in fields], dtype=np.float64)
        except ValueError:
            raise InvalidInputError(f'{source}: {key} holds a non-numeric value') from None
        if nums.size != shape[0] * shape[1]:
            raise InvalidInputError(
                f'{source}: {key} has {nums.size} values, expected {shape[0] * shape[1]} '
                f'({shape[0]}x{shape[1]})'
            )
        if not np.isfinite(nums).all():
            raise InvalidInputError(f'{source}: {key} holds NaN or inf')
        matrix = nums.reshape(shape)
        if key in NONSINGULAR_CALIB_KEYS and _is_singular(matrix[:, :3]):
            raise InvalidInputError(
                f'{source}: {key} is singular (its left 3x3 has rank '
                f'{np.linalg.matrix_rank(matrix[:, :3])}): not a valid '
                + ('camera projection' if key.startswith('P') else 'rotation')
            )
        calib[key] = matrix
    missing = [k for k in REQUIRED_CALIB_KEYS if k not in calib]
    if missing:
        raise InvalidInputError(f'{path}: calibration lacks {", ".join(missing)}')
    return calib


def _is_singular(matrix: np.ndarray) -> bool:
    singular_values = np.linalg.svd(matrix, compute_uv=False)
    return bool(
        singular_values[0] == 0 or singular_values[-1] < SINGULAR_RATIO * singular_values[0]
    )


def _format_matrix(values: np.ndarray) -> str:
    return ' '.join(f'{v:.12e}' for v in np.asarray(values, dtype=np.float64).ravel())


def write_calib(
    path: PathLike,
    P2: np.ndarray,
    R0_rect: np.ndarray,  # noqa: N803
    Tr_velo_to_cam: np.ndarray,
) -> None:  # noqa: N803
    """Write a VoD-style calibration file (P0/P1/P3 copy P2, empty ``Tr_imu_to_velo``).

    Args:
        path: Output file.
        P2: (3, 4) projection of the rectified camera (px).
        R0_rect: (3, 3) rectifying rotation.
        Tr_velo_to_cam: (3, 4) point sensor -> unrectified camera (m).
    """
    lines = [f'P{i}: {_format_matrix(P2)}' for i in range(4)]
    lines += [
        f'R0_rect: {_format_matrix(R0_rect)}',
        f'Tr_velo_to_cam: {_format_matrix(Tr_velo_to_cam)}',
        'Tr_imu_to_velo:',
    ]
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(lines) + '\n')


def calib_to_matrices(calib: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """The 4x4 matrices of the info contract.

    Args:
        calib: ``P2`` (3, 4), ``R0_rect`` (3, 3), ``Tr_velo_to_cam`` (3, 4) (see
            :func:`read_calib`).

    Returns:
        ``cam2img`` (P2 with a last row [0, 0, 0, 1]), ``lidar2cam``
        (R0_rect (padded) @ Tr_velo_to_cam (padded): point sensor -> rectified camera) and
        ``lidar2img`` (cam2img @ lidar2cam), all (4, 4) float64.

    Raises:
        ValueError: A key is missing, naming it.
    """
    missing = [k for k in REQUIRED_CALIB_KEYS if k not in calib]
    if missing:
        raise ValueError(f'calibration lacks {", ".join(missing)}')
    cam2img = np.eye(4)
    cam2img[:3, :4] = calib['P2']
    r0 = np.eye(4)
    r0[:3, :3] = calib['R0_rect']
    tr = np.eye(4)
    tr[:3, :4] = calib['Tr_velo_to_cam']
    lidar2cam = r0 @ tr
    return dict(cam2img=cam2img, lidar2cam=lidar2cam, lidar2img=cam2img @ lidar2cam)
