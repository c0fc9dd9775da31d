"""A small synthetic nuScenes dataset with Talk2Car command files, written on the fly.

:func:`write_talk2car_set` writes what ``NuScenes(version=..., dataroot=...)`` reads (the 13
JSON tables: log, map, sensor, calibrated_sensor, ego_pose, scene, sample, sample_data,
category, attribute, visibility, instance, sample_annotation, plus the map mask file), LiDAR
files for every key frame and sweep (x, y, z, intensity, ring; float32), and Talk2Car command
files in the release's format (``commands/{train,val,test}_commands.json``). The tests and the
documentation use it in place of nuScenes, which cannot be shipped.

The scenes are physically consistent: the ego vehicle drives along a curve; cars, trucks,
pedestrians, cones, debris ... stand or move on the ground plane (some outside the
detection classes); each LiDAR file holds ground returns and points on every object at that
sweep's time, in the LIDAR_TOP frame (x right, y forward, z up, 1.84 m above the ground).
Commands refer to objects the front camera sees, name their class and their side ("the red
car on the left"), and carry the referred box in the camera frame exactly as the release does
(computed here with our own transforms, not with the devkit, so that the converter's
cross-check and the tests compare two independent computations).

Light: numpy and pyquaternion only.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import os.path as osp
import struct
import zlib
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

DEFAULT_VERSION = 'v1.0-t2r-synthetic'
LIDAR_HEIGHT = 1.84  # m above the ground (nuScenes LIDAR_TOP)
IMAGE_SIZE = (1600, 900)  # width, height (px)
CAMERA_INTRINSIC = [[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]]
KEYFRAME_PERIOD = 0.5  # s (2 Hz annotations)
SWEEP_PERIOD = 0.05  # s (20 Hz LiDAR)

#: category -> (w, l, h) in metres, noun used in commands, whether it moves
_KINDS: Dict[str, Tuple[Tuple[float, float, float], str, bool]] = {
    'vehicle.car': ((1.9, 4.6, 1.6), 'car', True),
    'vehicle.truck': ((2.5, 7.5, 3.0), 'truck', True),
    'vehicle.bus.rigid': ((2.9, 11.0, 3.4), 'bus', True),
    'vehicle.bicycle': ((0.6, 1.7, 1.3), 'bike', True),
    'human.pedestrian.adult': ((0.7, 0.8, 1.75), 'pedestrian', True),
    'movable_object.trafficcone': ((0.4, 0.4, 1.0), 'cone', False),
    'movable_object.barrier': ((2.0, 0.5, 1.0), 'barrier', False),
    'movable_object.debris': ((0.8, 0.9, 0.5), 'debris', False),
    'animal': ((0.5, 1.0, 0.8), 'dog', True),
}
_COLORS = ('red', 'white', 'black', 'silver', 'blue', 'grey')
_VERBS = ('follow', 'park behind', 'stop next to', 'pull up beside', 'let me out near')


def _png_1x1() -> bytes:
    """A valid 1x1 grey-scale PNG (the map mask the devkit expects to exist)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack('>I', len(data)) + body + struct.pack('>I', zlib.crc32(body))

    header = struct.pack('>IIBBBBB', 1, 1, 8, 0, 0, 0, 0)
    return (
        b'\x89PNG\r\n\x1a\n'
        + chunk(b'IHDR', header)
        + chunk(b'IDAT', zlib.compress(b'\x00\xff'))
        + chunk(b'IEND', b'')
    )


def _yaw_quaternion(yaw: float) -> List[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _pose(rotation: Sequence[float], translation: Sequence[float]) -> np.ndarray:
    from pyquaternion import Quaternion

    mat = np.eye(4)
    mat[:3, :3] = Quaternion(list(rotation)).rotation_matrix
    mat[:3, 3] = translation
    return mat


#: LIDAR_TOP: x right, y forward, z up (a yaw of -90 deg from the ego frame).
LIDAR_CALIB = dict(translation=[0.94, 0.0, LIDAR_HEIGHT], rotation=_yaw_quaternion(-math.pi / 2))


def _camera_rotation() -> List[float]:
    """CAM_FRONT: x right, y down, z forward, in the ego frame (x forward, y left, z up)."""
    from pyquaternion import Quaternion

    cam2ego = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    return [float(v) for v in Quaternion(matrix=cam2ego).elements]


@dataclass
class _Object:
    category: str
    size: Tuple[float, float, float]  # w, l, h
    position: np.ndarray  # global x, y at t = 0 (m)
    yaw: float  # global heading (rad)
    speed: float  # m/s along the heading
    color: str

    def at(self, t: float) -> Tuple[np.ndarray, float]:
        """Centre (x, y, z; z = half the height) and yaw at time ``t`` (s)."""
        heading = np.array([math.cos(self.yaw), math.sin(self.yaw)])
        xy = self.position + heading * self.speed * t
        return np.array([xy[0], xy[1], self.size[2] / 2]), self.yaw


@dataclass
class _EgoPath:
    """The ego vehicle's drive: constant speed (m/s) and turn rate (rad/s) from a start."""

    start: np.ndarray  # global x, y (m)
    yaw: float  # heading at t = 0 (rad)
    speed: float
    turn: float

    def at(self, t: float) -> Tuple[List[float], List[float]]:
        """Ego pose at ``t`` (s): translation (m) and rotation quaternion (w, x, y, z)."""
        yaw = self.yaw + self.turn * t
        if abs(self.turn) < 1e-9:
            d = np.array([math.cos(self.yaw), math.sin(self.yaw)]) * self.speed * t
        else:  # the heading integrated exactly for a constant turn rate
            r = self.speed / self.turn
            d = r * np.array(
                [math.sin(yaw) - math.sin(self.yaw), math.cos(self.yaw) - math.cos(yaw)]
            )
        xy = self.start + d
        return [float(xy[0]), float(xy[1]), 0.0], _yaw_quaternion(yaw)


@dataclass(frozen=True)
class Talk2CarSet:
    """A synthetic nuScenes root with Talk2Car command files.

    Attributes:
        root: nuScenes root (``<version>/`` tables, ``samples/``, ``sweeps/``, ``maps/``).
        version: Table version folder.
        commands_dir: Folder of ``{split}_commands.json``.
        command_files: ``{split: command file}``.
        scene_splits: ``{split: scene tokens}``.
    """

    root: str
    version: str
    commands_dir: str
    command_files: Dict[str, str]
    scene_splits: Dict[str, List[str]] = field(default_factory=dict)


class _Writer:
    def __init__(self, root: str, version: str, seed: int) -> None:
        self.root = root
        self.version = version
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.tables: Dict[str, List[dict]] = {
            name: []
            for name in (
                'log',
                'map',
                'sensor',
                'calibrated_sensor',
                'ego_pose',
                'scene',
                'sample',
                'sample_data',
                'category',
                'attribute',
                'visibility',
                'instance',
                'sample_annotation',
            )
        }

    def token(self, *parts) -> str:
        text = '/'.join(str(p) for p in (self.seed,) + parts)
        return hashlib.sha1(text.encode()).hexdigest()[:32]

    def add(self, table: str, **record) -> dict:
        self.tables[table].append(record)
        return record

    def write_tables(self) -> None:
        folder = osp.join(self.root, self.version)
        os.makedirs(folder, exist_ok=True)
        for name, records in self.tables.items():
            with open(osp.join(folder, f'{name}.json'), 'w') as f:
                json.dump(records, f, indent=0)


def _lidar_points(
    rng: np.random.Generator, global2lidar: np.ndarray, objects: Sequence[_Object], t: float
) -> Tuple[np.ndarray, List[int]]:
    """Ground returns and object returns in the LiDAR frame; points per object."""
    ego_xy = np.linalg.inv(global2lidar)[:2, 3]
    radius = np.sqrt(rng.uniform(4, 55**2, 700))
    angle = rng.uniform(-math.pi, math.pi, 700)
    ground = np.stack(
        [ego_xy[0] + radius * np.cos(angle), ego_xy[1] + radius * np.sin(angle), np.zeros(700)], 1
    )
    clouds = [ground]
    counts = []
    for obj in objects:
        centre, yaw = obj.at(t)
        dist = float(np.linalg.norm(centre[:2] - ego_xy))
        n = int(np.clip(4000 / max(dist, 4.0), 6, 400)) if dist < 60 else 0
        w, length, h = obj.size
        local = rng.uniform(-0.5, 0.5, (n, 3)) * np.array([length, w, h]) * 0.95
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        clouds.append(local @ rot.T + centre)
        counts.append(n)
    xyz = np.concatenate(clouds)
    xyz = (global2lidar @ np.concatenate([xyz, np.ones((len(xyz), 1))], 1).T).T[:, :3]
    intensity = rng.uniform(0, 100, (len(xyz), 1))
    ring = rng.integers(0, 32, (len(xyz), 1)).astype(np.float64)
    return np.concatenate([xyz, intensity, ring], 1).astype(np.float32), counts


def _camera_box(cam2global: np.ndarray, centre: np.ndarray, yaw: float):
    """Box centre and orientation in the camera frame (the release's command box)."""
    from pyquaternion import Quaternion

    g2c = np.linalg.inv(cam2global)
    c = (g2c @ np.append(centre, 1.0))[:3]
    q = Quaternion(matrix=g2c[:3, :3], atol=1e-6) * Quaternion(_yaw_quaternion(yaw))
    return c, q


def _image_box(centre_cam: np.ndarray, q_cam, size) -> Optional[List[int]]:
    """Projected (x, y, w, h) of a camera-frame box, clipped to the image; None if unseen."""
    w, length, h = size
    corners = np.array(
        [
            [sx * length / 2, sy * w / 2, sz * h / 2]
            for sx in (-1, 1)
            for sy in (-1, 1)
            for sz in (-1, 1)
        ]
    )
    pts = corners @ q_cam.rotation_matrix.T + centre_cam
    if (pts[:, 2] < 0.5).any():
        return None
    uv = pts @ np.asarray(CAMERA_INTRINSIC).T
    uv = uv[:, :2] / uv[:, 2:3]
    x0, y0 = np.clip(uv.min(0), 0, IMAGE_SIZE)
    x1, y1 = np.clip(uv.max(0), 0, IMAGE_SIZE)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    return [int(x0), int(y0), int(x1 - x0), int(y1 - y0)]


def write_talk2car_set(
    root: str,
    num_scenes: int = 3,
    samples_per_scene: int = 3,
    sweeps_per_sample: int = 2,
    objects_per_scene: int = 8,
    commands_per_sample: int = 2,
    seed: int = 0,
    version: str = DEFAULT_VERSION,
    sample_token_field: str = 'sample_data',
) -> Talk2CarSet:
    """Write a synthetic nuScenes root and Talk2Car command files.

    Scenes go to the splits in turn: train, val, test (test commands carry no referent, as in
    the release).

    Args:
        root: Folder to create.
        num_scenes: Scenes (>= 1; 3 gives one per split).
        samples_per_scene: Annotated key frames per scene.
        sweeps_per_sample: LiDAR sweeps recorded before each key frame.
        objects_per_scene: Objects per scene (every category of :data:`_KINDS` cycles in).
        commands_per_sample: Commands per key frame (on different objects the camera sees).
        seed: Seed of everything random (the same seed writes the same files).
        version: Table version folder name.
        sample_token_field: What the commands' ``sample_token`` names: ``'sample_data'`` (the
            front camera's record, as in the release) or ``'sample'``.

    Returns:
        The :class:`Talk2CarSet`.
    """
    if sample_token_field not in ('sample_data', 'sample'):
        raise ValueError(
            f"sample_token_field must be 'sample_data' or 'sample', got {sample_token_field!r}"
        )
    w = _Writer(str(root), version, seed)
    rng = w.rng
    log = w.add(
        'log',
        token=w.token('log'),
        logfile='synthetic',
        vehicle='t2r',
        date_captured='2026-12-15',
        location='synthetic-town',
    )
    map_file = f'maps/{w.token("map")}.png'
    w.add(
        'map',
        token=w.token('map'),
        log_tokens=[log['token']],
        category='semantic_prior',
        filename=map_file,
    )
    os.makedirs(osp.join(w.root, 'maps'), exist_ok=True)
    with open(osp.join(w.root, map_file), 'wb') as f:
        f.write(_png_1x1())
    lidar_sensor = w.add(
        'sensor', token=w.token('sensor', 'lidar'), channel='LIDAR_TOP', modality='lidar'
    )
    cam_sensor = w.add(
        'sensor', token=w.token('sensor', 'cam'), channel='CAM_FRONT', modality='camera'
    )
    lidar_cs = w.add(
        'calibrated_sensor',
        token=w.token('cs', 'lidar'),
        sensor_token=lidar_sensor['token'],
        camera_intrinsic=[],
        **LIDAR_CALIB,
    )
    cam_cs = w.add(
        'calibrated_sensor',
        token=w.token('cs', 'cam'),
        sensor_token=cam_sensor['token'],
        translation=[1.70, 0.02, 1.51],
        rotation=_camera_rotation(),
        camera_intrinsic=CAMERA_INTRINSIC,
    )
    categories = {}
    for name in _KINDS:
        categories[name] = w.add(
            'category', token=w.token('category', name), name=name, description=name
        )
    for name in ('vehicle.moving', 'vehicle.parked', 'pedestrian.moving'):
        w.add('attribute', token=w.token('attribute', name), name=name, description=name)
    for level, text in enumerate(('v0-40', 'v40-60', 'v60-80', 'v80-100'), 1):
        w.add('visibility', token=str(level), level=text, description=text)
    for folder in ('samples/LIDAR_TOP', 'sweeps/LIDAR_TOP', 'samples/CAM_FRONT'):
        os.makedirs(osp.join(w.root, folder), exist_ok=True)

    splits = ('train', 'val', 'test')
    commands: Dict[str, List[dict]] = {s: [] for s in splits}
    scene_splits: Dict[str, List[str]] = {s: [] for s in splits}
    kinds = list(_KINDS)
    t_start = 1_533_151_600_000_000  # µs
    for si in range(num_scenes):
        split = splits[si % 3]
        scene_token = w.token('scene', si)
        scene_splits[split].append(scene_token)
        t0 = t_start + si * 100_000_000
        ego = _EgoPath(
            start=np.array([400.0 + 300 * si, 1100.0 + 50 * si]),
            yaw=float(rng.uniform(-math.pi, math.pi)),
            speed=float(rng.uniform(2, 6)),
            turn=float(rng.uniform(-0.05, 0.05)),
        )
        ego_start, ego_yaw0 = ego.start, ego.yaw

        objects = []
        heading = np.array([math.cos(ego_yaw0), math.sin(ego_yaw0)])
        left = np.array([-heading[1], heading[0]])
        for oi in range(objects_per_scene):
            cat = kinds[(oi + si) % len(kinds)]
            size, _, moves = _KINDS[cat]
            ahead, side = float(rng.uniform(8, 40)), float(rng.uniform(-9, 9))
            objects.append(
                _Object(
                    category=cat,
                    size=tuple(float(v * rng.uniform(0.9, 1.1)) for v in size),
                    position=ego_start + heading * ahead + left * side,
                    yaw=ego_yaw0 + float(rng.choice([0.0, math.pi, rng.uniform(-0.4, 0.4)])),
                    speed=float(rng.uniform(0.5, 5.0)) if moves and rng.random() < 0.5 else 0.0,
                    color=str(rng.choice(_COLORS)),
                )
            )
        instances = [
            w.add(
                'instance',
                token=w.token('instance', si, oi),
                category_token=categories[obj.category]['token'],
                nbr_annotations=samples_per_scene,
                first_annotation_token=w.token('ann', si, oi, 0),
                last_annotation_token=w.token('ann', si, oi, samples_per_scene - 1),
            )
            for oi, obj in enumerate(objects)
        ]
        sample_tokens = [w.token('sample', si, k) for k in range(samples_per_scene)]
        w.add(
            'scene',
            token=scene_token,
            log_token=log['token'],
            nbr_samples=samples_per_scene,
            first_sample_token=sample_tokens[0],
            last_sample_token=sample_tokens[-1],
            name=f'scene-{si:04d}',
            description='synthetic',
        )
        prev_lidar = ''
        for k, sample_token in enumerate(sample_tokens):
            t_key = t0 + int(k * KEYFRAME_PERIOD * 1e6)
            w.add(
                'sample',
                token=sample_token,
                timestamp=t_key,
                prev=sample_tokens[k - 1] if k else '',
                next=sample_tokens[k + 1] if k + 1 < samples_per_scene else '',
                scene_token=scene_token,
            )
            # LiDAR sweeps then the key frame, chained by prev / next.
            lidar_sds = []
            for j in range(sweeps_per_sample, -1, -1):
                ts = t_key - int(j * SWEEP_PERIOD * 1e6)
                key = j == 0
                sd_token = w.token('sd', 'lidar', si, k, j)
                translation, rotation = ego.at((ts - t0) / 1e6)
                pose = w.add(
                    'ego_pose',
                    token=w.token('pose', 'lidar', si, k, j),
                    timestamp=ts,
                    rotation=rotation,
                    translation=translation,
                )
                folder = 'samples' if key else 'sweeps'
                name = f'{folder}/LIDAR_TOP/t2r-{si:02d}__LIDAR_TOP__{ts}.pcd.bin'
                lidar2global = _pose(rotation, translation) @ _pose(
                    LIDAR_CALIB['rotation'], LIDAR_CALIB['translation']
                )
                points, counts = _lidar_points(
                    rng, np.linalg.inv(lidar2global), objects, (ts - t0) / 1e6
                )
                points.tofile(osp.join(w.root, name))
                sd = w.add(
                    'sample_data',
                    token=sd_token,
                    sample_token=sample_token,
                    ego_pose_token=pose['token'],
                    calibrated_sensor_token=lidar_cs['token'],
                    timestamp=ts,
                    fileformat='pcd',
                    is_key_frame=key,
                    height=0,
                    width=0,
                    filename=name,
                    prev=prev_lidar,
                    next='',
                )
                if prev_lidar:
                    next(r for r in w.tables['sample_data'] if r['token'] == prev_lidar)['next'] = (
                        sd_token
                    )
                prev_lidar = sd_token
                lidar_sds.append(sd)
                key_counts = counts
            # The camera key frame.
            cam_translation, cam_rotation = ego.at((t_key - t0) / 1e6)
            cam_pose = w.add(
                'ego_pose',
                token=w.token('pose', 'cam', si, k),
                timestamp=t_key,
                rotation=cam_rotation,
                translation=cam_translation,
            )
            cam_sd = w.add(
                'sample_data',
                token=w.token('sd', 'cam', si, k),
                sample_token=sample_token,
                ego_pose_token=cam_pose['token'],
                calibrated_sensor_token=cam_cs['token'],
                timestamp=t_key,
                fileformat='jpg',
                is_key_frame=True,
                height=IMAGE_SIZE[1],
                width=IMAGE_SIZE[0],
                filename=f'samples/CAM_FRONT/t2r-{si:02d}__CAM_FRONT__{t_key}.jpg',
                prev=w.token('sd', 'cam', si, k - 1) if k else '',
                next=w.token('sd', 'cam', si, k + 1) if k + 1 < samples_per_scene else '',
            )
            cam2global = _pose(cam_rotation, cam_translation) @ _pose(
                cam_cs['rotation'], cam_cs['translation']
            )
            visible = []
            for oi, obj in enumerate(objects):
                centre, yaw = obj.at((t_key - t0) / 1e6)
                ann_token = w.token('ann', si, oi, k)
                w.add(
                    'sample_annotation',
                    token=ann_token,
                    sample_token=sample_token,
                    instance_token=instances[oi]['token'],
                    visibility_token='4',
                    attribute_tokens=[],
                    translation=[float(v) for v in centre],
                    size=list(obj.size),
                    rotation=_yaw_quaternion(yaw),
                    prev=w.token('ann', si, oi, k - 1) if k else '',
                    next=w.token('ann', si, oi, k + 1) if k + 1 < samples_per_scene else '',
                    num_lidar_pts=int(key_counts[oi]),
                    num_radar_pts=0,
                )
                c_cam, q_cam = _camera_box(cam2global, centre, yaw)
                box_2d = _image_box(c_cam, q_cam, obj.size)
                if box_2d is not None:
                    visible.append((oi, ann_token, c_cam, q_cam, box_2d))
            chosen = [visible[i] for i in rng.permutation(len(visible))[:commands_per_sample]]
            for n, (oi, ann_token, c_cam, q_cam, box_2d) in enumerate(chosen):
                obj = objects[oi]
                side = 'right' if c_cam[0] > 0 else 'left'
                text = (
                    f'{_VERBS[(oi + k) % len(_VERBS)]} the {obj.color} '
                    f'{_KINDS[obj.category][1]} on the {side}'
                )
                cmd = dict(
                    scene_token=scene_token,
                    sample_token=cam_sd['token']
                    if sample_token_field == 'sample_data'
                    else sample_token,
                    command=text,
                    command_token=w.token('command', si, k, n),
                    t2c_img=f'img_{split}_{len(commands[split])}.jpg',
                )
                if split != 'test':
                    cmd.update(
                        translation=[float(v) for v in c_cam],
                        size=list(obj.size),
                        rotation=[str(float(v)) for v in q_cam.elements],
                        obj_name=obj.category,
                        box_token=ann_token,
                    )
                    cmd['2d_box'] = box_2d
                commands[split].append(cmd)
    w.write_tables()
    commands_dir = osp.join(w.root, 'commands')
    os.makedirs(commands_dir, exist_ok=True)
    files = {}
    for split in splits:
        if not scene_splits[split]:
            continue
        path = osp.join(commands_dir, f'{split}_commands.json')
        with open(path, 'w') as f:
            json.dump(dict(commands=commands[split], scene_tokens=scene_splits[split]), f)
        files[split] = path
    return Talk2CarSet(
        root=w.root,
        version=version,
        commands_dir=commands_dir,
        command_files=files,
        scene_splits={s: t for s, t in scene_splits.items() if t},
    )
