"""Talk2Car (commands on nuScenes) -> mmdet3d info files, one sample per command.

Talk2Car's command files (``{train,val,test}_commands.json`` of the Talk2Car release) hold a
JSON object ``{"commands": [...], "scene_tokens": [...]}``. Each command has ``command`` (the
text), ``command_token``, ``scene_token`` and ``sample_token``, and in train / val the referred
object: ``box_token`` (its nuScenes annotation), ``obj_name`` (its nuScenes category),
``translation``, ``size`` (w, l, h) and ``rotation`` (a w, x, y, z quaternion, the numbers
written as strings), ``2d_box`` (x, y, w, h in the front-camera image) and ``t2c_img``.

Two facts about the release that its README does not state, and how they are handled:

* ``sample_token`` names the front camera's ``sample_data`` record (Talk2Car's devkit reads it
  with ``nusc.get('sample_data', sample_token)``), although the README calls it a sample token.
  Both are accepted: a sample token, or a camera ``sample_data`` token (its sample is used).
* The command's box is in that camera's frame (x right, y down, z forward: the up axis of the
  boxes maps to -y). The converter brings it to the global frame with the camera's ego pose and
  calibration and refuses the command when it disagrees with the annotation ``box_token``
  (position, size or rotation), naming the file, the command and the difference.

:func:`create_talk2car_infos` (``t2r create-data --dataset talk2car``) writes
``talk2car_infos_<split>.pkl`` in mmdet3d's v2 nuScenes info layout (docs/talk2car.md): the
sample's LIDAR_TOP key frame and up to ``max_sweeps`` earlier sweeps with their calibration,
the front camera's calibration, the prompt, and as the one instance the referred annotation in
the LiDAR frame (gravity centre, l, w, h, yaw; velocity in the LiDAR frame). Test commands have
no referent and give samples without instances. One nuScenes frame may carry several commands;
each is its own sample. Light: numpy, pyquaternion and the nuScenes devkit only (no torch).
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import os.path as osp
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from t2r_plugin.datasets.vod_converter import _log, write_pickles_atomically
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.file_names import check_file_id
from t2r_plugin.io.vod_release import check_points_file, clean_prompt

TALK2CAR_SPLITS: Tuple[str, ...] = ('train', 'val', 'test')
INFO_VERSION = '1.0'
LIDAR_CHANNEL = 'LIDAR_TOP'
#: The camera whose image the commands were written for.
CAMERA_CHANNEL = 'CAM_FRONT'
#: Columns of a nuScenes LiDAR file: x, y, z (m), intensity, ring index.
NUM_LIDAR_FEATURES = 5
#: The 10 classes of the nuScenes detection benchmark, in mmdet3d's order.
DETECTION_CLASSES: Tuple[str, ...] = (
    'car',
    'truck',
    'trailer',
    'bus',
    'construction_vehicle',
    'bicycle',
    'motorcycle',
    'pedestrian',
    'traffic_cone',
    'barrier',
)
#: nuScenes category -> detection class (the benchmark's grouping); other categories (animal,
#: debris, strollers, ...) keep their category name and no detection class.
DETECTION_CLASS_OF: Dict[str, str] = {
    'vehicle.car': 'car',
    'vehicle.emergency.police': 'car',
    'vehicle.truck': 'truck',
    'vehicle.trailer': 'trailer',
    'vehicle.bus.bendy': 'bus',
    'vehicle.bus.rigid': 'bus',
    'vehicle.construction': 'construction_vehicle',
    'vehicle.bicycle': 'bicycle',
    'vehicle.motorcycle': 'motorcycle',
    'human.pedestrian.adult': 'pedestrian',
    'human.pedestrian.child': 'pedestrian',
    'human.pedestrian.construction_worker': 'pedestrian',
    'human.pedestrian.police_officer': 'pedestrian',
    'movable_object.trafficcone': 'traffic_cone',
    'movable_object.barrier': 'barrier',
}
#: Keys every command has; the referent keys are present in train / val, absent in test.
COMMAND_KEYS = ('command', 'command_token', 'scene_token', 'sample_token')
REFERENT_KEYS = ('box_token', 'obj_name', 'translation', 'size', 'rotation')
#: Default tolerances of the cross-check between a command's box and its annotation.
DEFAULT_TOLERANCE = dict(position=0.05, size=1e-3, angle=0.01)  # m, m, rad


#: Info file formats (as the Talk2Radar converter writes them): pickle or plain JSON.
INFO_FORMATS = ('pkl', 'json')


def info_file_name(split: str, info_format: str = 'pkl') -> str:
    """``talk2car_infos_<split>.<pkl|json>``: the info file of a split."""
    return f'talk2car_infos_{split}.{info_format}'


def detection_name(category: str) -> str:
    """The detection class of a nuScenes category, or the category itself when it has none."""
    return DETECTION_CLASS_OF.get(category, category)


# --------------------------------------------------------------------------------------------
# command files


@dataclass(frozen=True)
class Talk2CarCommand:
    """One validated Talk2Car command.

    Attributes:
        index: Position in the file's ``commands`` list.
        command: The text, whitespace collapsed.
        command_token: Unique id of the command.
        scene_token: nuScenes scene.
        sample_token: nuScenes sample, or the front camera's ``sample_data`` (see module doc).
        box_token: nuScenes annotation of the referred object (None in test files).
        obj_name: Its nuScenes category.
        translation: Box centre in the camera frame (m), x right, y down, z forward.
        size: Box size (w, l, h) in metres, nuScenes order.
        rotation: Box orientation in the camera frame, quaternion (w, x, y, z), unit norm.
        box_2d: Image box (x, y, w, h) in pixels, or None.
        image_name: ``t2c_img``, the name of the image in Talk2Car's own image folder, or None.
    """

    index: int
    command: str
    command_token: str
    scene_token: str
    sample_token: str
    box_token: Optional[str] = None
    obj_name: Optional[str] = None
    translation: Optional[Tuple[float, float, float]] = None
    size: Optional[Tuple[float, float, float]] = None
    rotation: Optional[Tuple[float, float, float, float]] = None
    box_2d: Optional[Tuple[float, float, float, float]] = None
    image_name: Optional[str] = None

    @property
    def has_referent(self) -> bool:
        """Whether the command names its referred object (train / val)."""
        return self.box_token is not None


def _numbers(
    value: Any, n: int, what: str, source: str, strings: bool = False
) -> Tuple[float, ...]:
    """``n`` finite numbers (numeric strings too when ``strings``), else an error."""
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise InvalidInputError(f'{source}: "{what}" must be a list of {n} numbers, got {value!r}')
    out = []
    for v in value:
        if isinstance(v, bool):
            v = None
        elif isinstance(v, str) and strings:
            try:
                v = float(v)
            except ValueError:
                v = None
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InvalidInputError(
                f'{source}: "{what}" must hold {n} finite numbers, got {value!r}'
            )
        out.append(float(v))
    return tuple(out)


def _token(item: dict, key: str, source: str) -> str:
    value = item[key]
    if not isinstance(value, str) or not value.strip():
        raise InvalidInputError(f'{source}: "{key}" must be a non-empty string, got {value!r}')
    return value.strip()


def _parse_command(item: Any, index: int, source: str) -> Talk2CarCommand:
    if not isinstance(item, dict):
        raise InvalidInputError(f'{source}: a command must be a JSON object')
    missing = [k for k in COMMAND_KEYS if k not in item]
    if missing:
        raise InvalidInputError(f'{source}: missing key(s) {", ".join(missing)}')
    text = item['command']
    if not isinstance(text, str):
        raise InvalidInputError(f'{source}: "command" must be a string, got {text!r}')
    fields: Dict[str, Any] = dict(
        index=index,
        command=clean_prompt(text, source),
        # tokens become file names (prompt_id, frame_id): checked where they enter
        command_token=check_file_id(_token(item, 'command_token', source), 'command_token', source),
        scene_token=_token(item, 'scene_token', source),
        sample_token=check_file_id(_token(item, 'sample_token', source), 'sample_token', source),
    )
    present = [k for k in REFERENT_KEYS if k in item]
    if present and len(present) < len(REFERENT_KEYS):
        lacking = [k for k in REFERENT_KEYS if k not in item]
        raise InvalidInputError(
            f'{source}: the referred object is incomplete: has {", ".join(present)} but lacks '
            f'{", ".join(lacking)}'
        )
    if present:
        size = _numbers(item['size'], 3, 'size', source)
        if min(size) <= 0:
            raise InvalidInputError(f'{source}: "size" must be positive (w, l, h), got {size}')
        rotation = _numbers(item['rotation'], 4, 'rotation', source, strings=True)
        norm = math.sqrt(sum(v * v for v in rotation))
        if abs(norm - 1.0) > 1e-3:
            raise InvalidInputError(
                f'{source}: "rotation" is not a unit quaternion (norm {norm:.6f})'
            )
        fields.update(
            box_token=_token(item, 'box_token', source),
            obj_name=_token(item, 'obj_name', source),
            translation=_numbers(item['translation'], 3, 'translation', source),
            size=size,
            rotation=tuple(v / norm for v in rotation),
        )
    if item.get('2d_box') is not None:
        box = _numbers(item['2d_box'], 4, '2d_box', source)
        if box[2] < 0 or box[3] < 0:
            raise InvalidInputError(f'{source}: "2d_box" has a negative width or height')
        fields['box_2d'] = box
    if item.get('t2c_img') is not None:
        fields['image_name'] = _token(item, 't2c_img', source)
    return Talk2CarCommand(**fields)


def load_talk2car_commands(path: str) -> List[Talk2CarCommand]:
    """Read and validate a Talk2Car command file.

    Args:
        path: ``train_commands.json``, ``val_commands.json`` or ``test_commands.json``.

    Returns:
        One :class:`Talk2CarCommand` per entry of ``commands``, in file order.

    Raises:
        InvalidInputError: (a ``ValueError``) a missing or unreadable file, invalid JSON, or
            a command with a missing or malformed field, naming the file and
            ``commands[<index>]``; also a command token used twice, or a file whose commands
            mix entries with and without a referred object.
    """
    if not osp.isfile(path):
        raise InvalidInputError(f'{path}: Talk2Car command file not found')
    try:
        with open(path, encoding='utf-8') as f:
            data = json.load(f)
    except UnicodeDecodeError as err:
        raise InvalidInputError(f'{path}: not UTF-8 text (byte {err.start})') from None
    except json.JSONDecodeError as err:
        raise InvalidInputError(
            f'{path}: not valid JSON ({err.msg} at line {err.lineno}, column {err.colno})'
        ) from None
    except RecursionError:
        raise InvalidInputError(f'{path}: JSON nested too deeply to be a command file') from None
    if not isinstance(data, dict) or not isinstance(data.get('commands'), list):
        raise InvalidInputError(
            f'{path}: expected a JSON object with a "commands" list (Talk2Car command file)'
        )
    scenes = data.get('scene_tokens')
    if scenes is not None and not (
        isinstance(scenes, list) and all(isinstance(s, str) for s in scenes)
    ):
        raise InvalidInputError(f'{path}: "scene_tokens" must be a list of strings')
    commands = [
        _parse_command(item, i, f'{path}: commands[{i}]') for i, item in enumerate(data['commands'])
    ]
    seen: Dict[str, int] = {}
    for cmd in commands:
        first = seen.setdefault(cmd.command_token, cmd.index)
        if first != cmd.index:
            raise InvalidInputError(
                f'{path}: commands[{cmd.index}]: command_token {cmd.command_token} is also the '
                f'token of commands[{first}]'
            )
    with_ref = {c.has_referent for c in commands}
    if len(with_ref) == 2:
        odd = next(c for c in commands if c.has_referent != commands[0].has_referent)
        raise InvalidInputError(
            f'{path}: commands[{odd.index}] {"has" if odd.has_referent else "lacks"} a referred '
            f'object, unlike commands[0]; a file is either train/val (all) or test (none)'
        )
    return commands


# --------------------------------------------------------------------------------------------
# geometry (nuScenes records -> matrices)


def _quaternion(wxyz: Sequence[float]):
    from pyquaternion import Quaternion

    return Quaternion(list(wxyz))


def pose_matrix(rotation: Sequence[float], translation: Sequence[float]) -> np.ndarray:
    """4x4 rigid transform of a nuScenes record (``rotation`` w, x, y, z; ``translation`` m)."""
    mat = np.eye(4)
    mat[:3, :3] = _quaternion(rotation).rotation_matrix
    mat[:3, 3] = np.asarray(translation, dtype=np.float64)
    return mat


def _sensor_to_global(nusc, sd_rec: dict) -> np.ndarray:
    """4x4 transform sensor -> ego (at the record's time) -> global."""
    cs = nusc.get('calibrated_sensor', sd_rec['calibrated_sensor_token'])
    pose = nusc.get('ego_pose', sd_rec['ego_pose_token'])
    return pose_matrix(pose['rotation'], pose['translation']) @ pose_matrix(
        cs['rotation'], cs['translation']
    )


def _angle_between(q1, q2) -> float:
    """Rotation angle (rad) between two orientations (sign of the quaternions ignored)."""
    dot = abs(float(np.dot(q1.elements, q2.elements)))
    return 2.0 * math.acos(min(1.0, dot))


def lidar_box(ann: dict, global_to_lidar: np.ndarray) -> List[float]:
    """An annotation's box in a LiDAR frame, as mmdet3d's nuScenes infos store it.

    Args:
        ann: ``sample_annotation`` record (global frame).
        global_to_lidar: 4x4 transform global -> LiDAR.

    Returns:
        ``[x, y, z, l, w, h, yaw]``: gravity centre (m), l = nuScenes size[1], w = size[0], h,
        and the yaw of the box's length axis from the LiDAR x axis (rad, the devkit's
        ``Box.orientation.yaw_pitch_roll[0]`` in that frame).
    """
    from pyquaternion import Quaternion

    centre = global_to_lidar @ np.append(np.asarray(ann['translation'], dtype=np.float64), 1.0)
    rot = Quaternion(matrix=global_to_lidar[:3, :3], atol=1e-6) * _quaternion(ann['rotation'])
    w, length, h = (float(v) for v in ann['size'])
    return [float(v) for v in centre[:3]] + [length, w, h, float(rot.yaw_pitch_roll[0])]


# --------------------------------------------------------------------------------------------
# conversion


@dataclass
class _Frame:
    """What every command of one nuScenes sample shares (computed once per sample)."""

    info: dict
    global_to_lidar: np.ndarray  # 4x4


def _load_nuscenes(root: str, version: str):
    table_root = osp.join(root, version)
    if not osp.isdir(root):
        raise InvalidInputError(f'{root}: nuScenes root not found')
    if not osp.isfile(osp.join(table_root, 'sample.json')):
        found = sorted(d for d in os.listdir(root) if osp.isfile(osp.join(root, d, 'sample.json')))
        raise InvalidInputError(
            f'{table_root}: no nuScenes tables of version {version!r}'
            + (f' (found: {", ".join(found)}; choose one with --nuscenes-version)' if found else '')
        )
    from nuscenes.nuscenes import NuScenes

    with contextlib.redirect_stdout(io.StringIO()):  # the devkit prints its table counts
        try:
            nusc = NuScenes(version=version, dataroot=root, verbose=False)
        except (
            AssertionError,
            KeyError,
            IndexError,
            TypeError,
            AttributeError,
            ValueError,
            RecursionError,
        ) as err:
            # a table of the wrong type (a dict or a string where a list of records belongs)
            # surfaces as any of these deep in the devkit: name the table
            raise InvalidInputError(
                _table_problem(table_root)
                or f'{table_root}: cannot load the nuScenes tables ({type(err).__name__}: {err})'
            ) from None
    for table in nusc.table_names:  # a wrong type the devkit accepted (an empty dict)
        records = getattr(nusc, table, None)
        if not isinstance(records, list) or (records and not isinstance(records[0], dict)):
            raise InvalidInputError(
                _table_problem(table_root) or f'{table_root}/{table}.json: not a nuScenes table'
            )
    return nusc


def _table_problem(table_root: str) -> Optional[str]:
    """The first nuScenes table of ``table_root`` that is not a list of records, or None."""
    for name in sorted(os.listdir(table_root)):
        if not name.endswith('.json'):
            continue
        path = osp.join(table_root, name)
        try:
            with open(path, encoding='utf-8') as f:
                table = json.load(f)
        except (OSError, ValueError, RecursionError) as err:
            return f'{path}: not a readable nuScenes table ({type(err).__name__})'
        if not isinstance(table, list) or not all(
            isinstance(r, dict) and isinstance(r.get('token', ''), str) for r in table
        ):
            kind = type(table).__name__ if not isinstance(table, list) else 'list of non-records'
            return (
                f'{path}: a nuScenes table is a list of records (dicts with a token), got a {kind}'
            )
    return None


def _resolve(nusc, cmd: Talk2CarCommand, source: str) -> Tuple[dict, dict]:
    """The command's nuScenes sample and the camera ``sample_data`` its box is expressed in."""
    token = cmd.sample_token
    if token in nusc._token2ind['sample']:
        sample = nusc.get('sample', token)
        if CAMERA_CHANNEL not in sample['data']:
            raise InvalidInputError(f'{source}: sample {token} has no {CAMERA_CHANNEL} image')
        cam = nusc.get('sample_data', sample['data'][CAMERA_CHANNEL])
    elif token in nusc._token2ind['sample_data']:
        cam = nusc.get('sample_data', token)
        if cam['sensor_modality'] != 'camera':
            raise InvalidInputError(
                f'{source}: sample_token {token} is a {cam["channel"]} sample_data record, not a '
                f'sample or a camera image'
            )
        sample = nusc.get('sample', cam['sample_token'])
    else:
        raise InvalidInputError(
            f'{source}: sample_token {token} is neither a nuScenes sample nor a sample_data '
            f'record of these tables (another nuScenes version?)'
        )
    if sample['scene_token'] != cmd.scene_token:
        raise InvalidInputError(
            f'{source}: scene_token {cmd.scene_token} disagrees with the scene '
            f'{sample["scene_token"]} of sample {sample["token"]}'
        )
    if LIDAR_CHANNEL not in sample['data']:
        raise InvalidInputError(f'{source}: sample {sample["token"]} has no {LIDAR_CHANNEL}')
    return sample, cam


def _frame_info(nusc, sample: dict, cam: dict, max_sweeps: int, validate_points: bool) -> _Frame:
    root = nusc.dataroot
    lidar = nusc.get('sample_data', sample['data'][LIDAR_CHANNEL])
    lidar_path = osp.join(root, lidar['filename'])
    check_points_file(lidar_path, NUM_LIDAR_FEATURES, full=validate_points)
    lidar_cs = nusc.get('calibrated_sensor', lidar['calibrated_sensor_token'])
    lidar_pose = nusc.get('ego_pose', lidar['ego_pose_token'])
    lidar2ego = pose_matrix(lidar_cs['rotation'], lidar_cs['translation'])
    ego2global = pose_matrix(lidar_pose['rotation'], lidar_pose['translation'])
    lidar2global = ego2global @ lidar2ego
    global2lidar = np.linalg.inv(lidar2global)

    sweeps = []
    rec = lidar
    while len(sweeps) < max_sweeps and rec['prev']:
        rec = nusc.get('sample_data', rec['prev'])
        path = osp.join(root, rec['filename'])
        check_points_file(path, NUM_LIDAR_FEATURES, full=False)
        sweep2lidar = global2lidar @ _sensor_to_global(nusc, rec)
        cs = nusc.get('calibrated_sensor', rec['calibrated_sensor_token'])
        pose = nusc.get('ego_pose', rec['ego_pose_token'])
        sweeps.append(
            dict(
                lidar_points=dict(
                    lidar_path=rec['filename'],
                    lidar2ego=pose_matrix(cs['rotation'], cs['translation']).tolist(),
                    # The inverse of sweep -> key-frame LiDAR, as mmdet3d's nuScenes infos store
                    # it (LoadPointsFromMultiSweeps reads it).
                    lidar2sensor=np.linalg.inv(sweep2lidar).tolist(),
                ),
                ego2global=pose_matrix(pose['rotation'], pose['translation']).tolist(),
                timestamp=rec['timestamp'] / 1e6,
                sample_data_token=rec['token'],
            )
        )

    cam_cs = nusc.get('calibrated_sensor', cam['calibrated_sensor_token'])
    cam2global = _sensor_to_global(nusc, cam)
    lidar2cam = np.linalg.inv(cam2global) @ lidar2global
    cam2img = np.eye(4)
    cam2img[:3, :3] = np.asarray(cam_cs['camera_intrinsic'], dtype=np.float64)
    info = dict(
        token=sample['token'],
        frame_id=sample['token'],
        scene_token=sample['scene_token'],
        timestamp=sample['timestamp'] / 1e6,
        ego2global=ego2global.tolist(),
        lidar_points=dict(
            num_pts_feats=NUM_LIDAR_FEATURES,
            lidar_path=osp.basename(lidar['filename']),
            lidar2ego=lidar2ego.tolist(),
            sample_data_token=lidar['token'],
        ),
        lidar_sweeps=sweeps,
        images={
            cam['channel']: dict(
                img_path=osp.basename(cam['filename']),
                height=int(cam.get('height') or 0),
                width=int(cam.get('width') or 0),
                cam2img=cam2img.tolist(),
                lidar2cam=lidar2cam.tolist(),
                lidar2img=(cam2img @ lidar2cam).tolist(),
                cam2ego=pose_matrix(cam_cs['rotation'], cam_cs['translation']).tolist(),
                sample_data_token=cam['token'],
                timestamp=cam['timestamp'] / 1e6,
            )
        },
    )
    return _Frame(info, global2lidar)


def _check_command_box(
    nusc, cmd: Talk2CarCommand, ann: dict, cam: dict, tolerance: Dict[str, float], source: str
) -> None:
    """Refuse a command whose camera-frame box is not its annotation (see module doc)."""
    from pyquaternion import Quaternion

    cam2global = _sensor_to_global(nusc, cam)
    centre = (cam2global @ np.append(np.asarray(cmd.translation), 1.0))[:3]
    offset = float(np.linalg.norm(centre - np.asarray(ann['translation'], dtype=np.float64)))
    size_diff = float(np.abs(np.asarray(cmd.size) - np.asarray(ann['size'], dtype=float)).max())
    rot = Quaternion(matrix=cam2global[:3, :3], atol=1e-6) * _quaternion(cmd.rotation)
    angle = _angle_between(rot, _quaternion(ann['rotation']))
    problems = []
    if offset > tolerance['position']:
        problems.append(f'its centre is {offset:.3f} m from the annotation')
    if size_diff > tolerance['size']:
        problems.append(f'its size {list(cmd.size)} differs from {list(ann["size"])}')
    if angle > tolerance['angle']:
        problems.append(f'its rotation differs by {math.degrees(angle):.2f} deg')
    if problems:
        raise InvalidInputError(
            f"{source}: the command's box, read in the {cam['channel']} frame of sample_data "
            f'{cam["token"]}, is not annotation {cmd.box_token}: {"; ".join(problems)}'
        )


def _referent(
    nusc, cmd: Talk2CarCommand, sample: dict, cam: dict, frame: _Frame, tolerance, source: str
) -> dict:
    if cmd.box_token not in nusc._token2ind['sample_annotation']:
        raise InvalidInputError(
            f'{source}: box_token {cmd.box_token} is not a nuScenes annotation of these tables'
        )
    ann = nusc.get('sample_annotation', cmd.box_token)
    if ann['sample_token'] != sample['token']:
        raise InvalidInputError(
            f'{source}: annotation {cmd.box_token} belongs to sample {ann["sample_token"]}, not '
            f"to the command's sample {sample['token']}"
        )
    if ann['category_name'] != cmd.obj_name:
        raise InvalidInputError(
            f"{source}: obj_name {cmd.obj_name!r} disagrees with the annotation's category "
            f'{ann["category_name"]!r}'
        )
    _check_command_box(nusc, cmd, ann, cam, tolerance, source)
    bbox_3d = lidar_box(ann, frame.global_to_lidar)
    # the devkit's global velocity (NaN: unknown -> 0, as mmdet3d's dataset does), rotated
    velocity = frame.global_to_lidar[:3, :3] @ np.nan_to_num(nusc.box_velocity(cmd.box_token))
    name = detection_name(ann['category_name'])
    label = DETECTION_CLASSES.index(name) if name in DETECTION_CLASSES else -1
    return dict(
        bbox_3d=bbox_3d,
        bbox_label=label,
        bbox_label_3d=label,
        name=name,
        category=ann['category_name'],
        velocity=[float(velocity[0]), float(velocity[1])],
        num_lidar_pts=int(ann['num_lidar_pts']),
        num_radar_pts=int(ann['num_radar_pts']),
        bbox_3d_isvalid=bool(ann['num_lidar_pts'] + ann['num_radar_pts'] > 0),
        box_token=cmd.box_token,
    )


def convert_talk2car_split(
    nusc,
    commands: Sequence[Talk2CarCommand],
    path: str,
    max_sweeps: int = 10,
    tolerance: Optional[Dict[str, float]] = None,
    validate_points: bool = True,
) -> List[dict]:
    """The info entries of one command file (``sample_idx`` 0, 1, ... in file order).

    Args:
        nusc: The loaded ``nuscenes.nuscenes.NuScenes``.
        commands: The file's commands (:func:`load_talk2car_commands`).
        path: The command file, for error messages.
        max_sweeps: Earlier LiDAR sweeps per sample (mmdet3d's nuScenes default: 10).
        tolerance: ``position`` (m), ``size`` (m), ``angle`` (rad) of the cross-check of each
            command's box against its annotation (:data:`DEFAULT_TOLERANCE`).
        validate_points: Decode every key-frame LiDAR file and reject empty / NaN clouds (sweep
            files are checked for existence and size only).

    Returns:
        One entry per command (see the module docstring and docs/talk2car.md).
    """
    tolerance = dict(DEFAULT_TOLERANCE, **(tolerance or {}))
    frames: Dict[str, _Frame] = {}
    data_list = []
    for cmd in commands:
        source = f'{path}: commands[{cmd.index}]'
        sample, cam = _resolve(nusc, cmd, source)
        key = sample['token'] + '/' + cam['token']
        if key not in frames:
            frames[key] = _frame_info(nusc, sample, cam, max_sweeps, validate_points)
        frame = frames[key]
        instances = []
        referent = dict(image_box=list(cmd.box_2d) if cmd.box_2d else None, image=cmd.image_name)
        if cmd.has_referent:
            instances.append(_referent(nusc, cmd, sample, cam, frame, tolerance, source))
            referent.update(box_token=cmd.box_token, category=cmd.obj_name)
        info = copy.deepcopy(frame.info)  # an independent copy per command
        info.update(
            sample_idx=len(data_list),
            prompt=cmd.command,
            prompt_id=cmd.command_token,
            command_token=cmd.command_token,
            command_index=cmd.index,
            instances=instances,
            referent=referent,
        )
        data_list.append(info)
    return data_list


def check_command_splits(commands: Dict[str, List[Talk2CarCommand]], files: Dict[str, str]) -> None:
    """Refuse command files without any command and a command in two splits.

    An empty split (others have commands) is warned of.

    Args:
        commands: The commands of each split.
        files: The command file of each split, for the messages.

    Raises:
        InvalidInputError: Every file is empty (the run would write empty info files), or a
            ``command_token`` is in two splits (leakage between train and test), naming both
            files.
    """
    empty = [split for split, cmds in commands.items() if not cmds]
    if len(empty) == len(commands):
        raise InvalidInputError(
            f'{", ".join(files[s] for s in empty)}: no command in any Talk2Car command file; '
            f'nothing to convert'
        )
    for split in empty:
        _log(f'create-data: warning: {files[split]}: no commands; the {split} info file is empty')
    owner: Dict[str, str] = {}
    for split, cmds in commands.items():
        for cmd in cmds:
            other = owner.setdefault(cmd.command_token, split)
            if other != split:
                raise InvalidInputError(
                    f'split leakage: command_token {cmd.command_token} is in both '
                    f'{files[other]} and {files[split]} (commands[{cmd.index}])'
                )


def create_talk2car_infos(
    nuscenes_root: str,
    commands_dir: str,
    out_dir: str,
    version: str = 'v1.0-trainval',
    splits: Sequence[str] = TALK2CAR_SPLITS,
    max_sweeps: int = 10,
    tolerance: Optional[Dict[str, float]] = None,
    validate_points: bool = True,
    info_format: str = 'pkl',
) -> Dict[str, str]:
    """Write ``<out_dir>/talk2car_infos_<split>.pkl`` for every command file present.

    Every split is converted before anything is written, and the files are then written
    atomically together, so a failed run leaves earlier outputs as they were.

    Args:
        nuscenes_root: nuScenes root (``<version>/`` tables, ``samples/``, ``sweeps/``); the
            info paths are relative to it.
        commands_dir: Folder of ``{split}_commands.json`` (or a ``commands/`` sub-folder of
            it, the layout of the Talk2Car repository's ``data/``).
        out_dir: Output folder (created).
        version: nuScenes table version (Talk2Car is built on ``v1.0-trainval``).
        splits: Splits to convert; a split without a command file is skipped (logged).
        max_sweeps: See :func:`convert_talk2car_split`.
        tolerance: See :func:`convert_talk2car_split`.
        validate_points: See :func:`convert_talk2car_split`.
        info_format: ``pkl`` or ``json`` (the same content as plain data).

    Returns:
        ``{split: written info file}``.

    Raises:
        InvalidInputError: No command file at all, or bad input (named).
    """
    if info_format not in INFO_FORMATS:
        raise InvalidInputError(f'info_format must be one of {INFO_FORMATS}, got {info_format!r}')
    if max_sweeps < 0:
        raise InvalidInputError(f'max_sweeps must be >= 0, got {max_sweeps}')
    if not osp.isdir(commands_dir):
        raise InvalidInputError(f'{commands_dir}: Talk2Car commands folder not found')
    folder = commands_dir
    names = [f'{split}_commands.json' for split in splits]
    if not any(osp.isfile(osp.join(folder, n)) for n in names) and osp.isdir(
        osp.join(commands_dir, 'commands')
    ):
        folder = osp.join(commands_dir, 'commands')
    files = {
        s: osp.join(folder, n) for s, n in zip(splits, names) if osp.isfile(osp.join(folder, n))
    }
    if not files:
        raise InvalidInputError(
            f'{commands_dir}: no Talk2Car command file ({", ".join(names)}) found'
        )
    for split in splits:
        if split not in files:
            _log(f'create-data: {osp.join(folder, split + "_commands.json")} not found, skipping')
    commands = {split: load_talk2car_commands(path) for split, path in files.items()}
    check_command_splits(commands, files)
    nusc = _load_nuscenes(nuscenes_root, version)
    outputs: Dict[str, object] = {}
    written: Dict[str, str] = {}
    for split, path in files.items():
        data_list = convert_talk2car_split(
            nusc, commands[split], path, max_sweeps, tolerance, validate_points
        )
        metainfo = dict(
            dataset='Talk2Car',
            info_version=INFO_VERSION,
            version=version,
            split=split,
            classes=list(DETECTION_CLASSES),
            data_root=osp.abspath(nuscenes_root),
            commands_file=osp.abspath(path),
        )
        out = osp.join(out_dir, info_file_name(split, info_format))
        outputs[out] = dict(metainfo=metainfo, data_list=data_list)
        written[split] = out
        frames = len({d['token'] for d in data_list})
        _log(
            f'create-data: {split}: {len(data_list)} commands on {frames} nuScenes samples '
            f'({sum(bool(d["instances"]) for d in data_list)} with a referred object) -> {out}'
        )
    if osp.exists(out_dir) and not osp.isdir(out_dir):
        raise InvalidInputError(f'{out_dir}: output folder is an existing file')
    os.makedirs(out_dir, exist_ok=True)
    write_pickles_atomically(outputs)
    return written
