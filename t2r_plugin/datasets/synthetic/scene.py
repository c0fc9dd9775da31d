"""Synthetic scenes: agents, VoD-like calibration, radar returns, labels and prompts of a frame.

:func:`synthesize_frame` builds one frame, deterministic for ``(seed, frame_index)``: the
agents (:class:`SyntheticObject`, radar frame), their KITTI labels (camera frame, written by
:mod:`t2r_plugin.io.kitti`), the points of one sensor with per-point ownership, and prompts of
the grammar (:mod:`t2r_plugin.datasets.synthetic.grammar`) with their exact referents. The
scene (calibration, agents, prompts, labels) is the same for every sensor; only the points
differ: radar returns accumulated over the sensor's scans, or LiDAR-like surface points seen
from a roof-mounted LiDAR (:data:`LIDAR_ORIGIN`). The package docstring
(:mod:`t2r_plugin.datasets.synthetic`) says what makes the scenes learnable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.geometry import clip_image_boxes, image_box_extent, observation_angle, wrap_angle
from t2r_plugin.io.kitti import KittiObject, calib_to_matrices
from t2r_plugin.io.vod_release import SENSOR_NUM_SCANS, VOD_IMAGE_SHAPE

from .grammar import (
    GroundingQuery,
    ObjectKinematics,
    constraints_all_matter,
    counterfactuals,
    referents_of,
    render_query,
    sample_query,
)

#: VoD-like camera intrinsics (px): fx, fy, cx, cy of the rectified left camera.
CAMERA_INTRINSICS = (1495.468642, 1495.468642, 961.272442, 624.89592)
#: Radar scan period (s): the ZF FRGen21 runs at about 13 Hz.
SCAN_PERIOD = 0.077
#: Height of the ground below the radar origin (m).
GROUND_Z = -0.75
#: Agents are placed at most this far off the radar axis (rad), inside the camera image.
AGENT_MAX_AZIMUTH = math.radians(28.0)
#: Radar field of view (rad, half angle) and maximum range (m) for clutter.
RADAR_HALF_FOV = math.radians(60.0)
RADAR_MAX_RANGE = 50.0

# Class statistics. ``points``: mean returns per object for 1 / 3 / 5 accumulated scans
# (Talk2Radar paper, Table II). ``rcs``: mean and spread (dBsm). ``doppler``: micro-Doppler
# spread (m/s) of moving limbs / wheels.
CLASS_SPECS: Dict[str, dict] = {
    'Car': dict(
        length=(3.9, 4.8),
        width=(1.7, 1.95),
        height=(1.4, 1.7),
        speed=(3.0, 12.0),
        p_static=0.4,
        rcs=(8.0, 5.0),
        doppler=0.05,
        points={1: 3.6, 3: 11.8, 5: 18.7},
    ),
    'Cyclist': dict(
        length=(1.6, 1.9),
        width=(0.55, 0.8),
        height=(1.6, 1.9),
        speed=(2.5, 6.5),
        p_static=0.25,
        rcs=(-1.0, 4.0),
        doppler=0.3,
        points={1: 3.8, 3: 9.6, 5: 12.1},
    ),
    'Pedestrian': dict(
        length=(0.45, 0.75),
        width=(0.5, 0.75),
        height=(1.55, 1.9),
        speed=(0.8, 1.9),
        p_static=0.35,
        rcs=(-6.0, 4.0),
        doppler=0.4,
        points={1: 2.0, 3: 5.3, 5: 7.4},
        gain=1.1,
    ),
}
CLASS_PROBS = {'Car': 0.45, 'Pedestrian': 0.30, 'Cyclist': 0.25}
# Returns per object fall off with range r (m) as exp(-r / 20); RANGE_GAIN (times a class's
# ``gain``, 1 unless set: pedestrians stand farther out, on sidewalks) makes the class means
# above hold on average over the placement distribution (measured: see docs/data.md).
RANGE_DECAY = 20.0
RANGE_GAIN = 3.5
#: Agents are placed so that they stay in the radar's view over this many scans, for every
#: sensor: the folders of one frame show the same scene.
LAYOUT_SCANS = max(SENSOR_NUM_SCANS.values())
#: Where the LiDAR sits in the radar frame (m): on the roof, 1.3 m behind and 1.2 m above the
#: radar (VoD's Velodyne is roof-mounted); the LiDAR frame is the radar frame moved there.
LIDAR_ORIGIN = (-1.3, 0.0, 1.2)
#: LiDAR-like sampling: surface points per m^2 of visible face at 1 m (falls off with r^2),
#: ground and facade points per frame, and the range kept (m).
LIDAR_DENSITY = 2500.0
LIDAR_GROUND_POINTS = 2500
LIDAR_FACADE_POINTS = 900
LIDAR_MAX_RANGE = 70.0


@dataclass
class SyntheticObject:
    """An agent of a synthetic scene, in the radar frame (x forward, y left, z up).

    Attributes:
        category: 'Car', 'Pedestrian' or 'Cyclist'.
        center: Bottom centre (x, y, z) at the current scan (m).
        size: (l, w, h) (m).
        heading: Yaw of the length axis from +x, counter-clockwise (rad).
        velocity: Ground velocity (vx, vy) (m/s).
    """

    category: str
    center: Tuple[float, float, float]
    size: Tuple[float, float, float]
    heading: float
    velocity: Tuple[float, float]

    @property
    def kinematics(self) -> ObjectKinematics:
        """What the prompt grammar evaluates: class, centre (x, y) and ground velocity."""
        return ObjectKinematics(
            self.category, self.center[0], self.center[1], self.velocity[0], self.velocity[1]
        )


@dataclass
class SyntheticPrompt:
    """A prompt of a frame with its referents (indices into ``SyntheticFrame.objects``)."""

    text: str
    query: GroundingQuery
    referents: List[int]
    tags: List[str]


@dataclass
class SyntheticFrame:
    """One synthetic frame.

    Attributes:
        frame_id: 5-digit id.
        points: (N, 7) float32 radar points (x, y, z, RCS, v_r, v_r_compensated, time), or for
            the ``lidar`` sensor (N, 4) float32 LiDAR points (x, y, z, reflectance in [0, 1])
            in the LiDAR frame.
        point_owner: (N,) int32, index of the object that produced each point, -1 for clutter
            and ghosts.
        objects: The agents, in the radar frame (for every sensor).
        labels: KITTI label of each agent (camera frame), same order as ``objects``.
        calib: ``P2`` (3, 4), ``R0_rect`` (3, 3), ``Tr_velo_to_cam`` (3, 4): the point
            sensor (radar, or the LiDAR) to the camera.
        prompts: The frame's prompts (the first one goes to ``prompt/`` and ``label_2/``).
        ego_speed: Ego speed along +x (m/s).
        num_scans: Accumulated scans (``time`` runs 0 .. -(num_scans - 1)), taken
            :data:`SCAN_PERIOD` apart; 1 for the LiDAR.
        sensor: The sensor folder the points are for.
        sensor_origin: The point sensor's origin in the radar frame (m): zeros for radar,
            :data:`LIDAR_ORIGIN` for the LiDAR (``points[:, :3] + sensor_origin`` is in the
            radar frame of ``objects``).
    """

    frame_id: str
    points: np.ndarray
    point_owner: np.ndarray
    objects: List[SyntheticObject]
    labels: List[KittiObject]
    calib: Dict[str, np.ndarray]
    prompts: List[SyntheticPrompt]
    ego_speed: float
    num_scans: int
    sensor: str = 'radar_5frames'
    sensor_origin: Tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def lidar2cam(self) -> np.ndarray:
        """(4, 4) radar -> rectified camera (``R0_rect @ Tr_velo_to_cam``)."""
        return calib_to_matrices(self.calib)['lidar2cam']


# --------------------------------------------------------------------------------------------
# geometry helpers


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if axis == 'x':
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 'y':
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def vod_like_calibration(rng: np.random.Generator) -> Dict[str, np.ndarray]:
    """A VoD-like radar -> camera calibration with a small per-frame jitter.

    The camera sits about 1.45 m behind and 0.95 m above the radar; radar and camera axes
    differ by the axis permutation (camera x right, y down, z forward) and sub-degree mounting
    angles; R0_rect is a small rectifying rotation.
    """
    fx, fy, cx, cy = CAMERA_INTRINSICS
    P2 = np.array([[fx, 0.0, cx, 0.0], [0.0, fy, cy, 0.0], [0.0, 0.0, 1.0, 0.0]])
    axes = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    jitter = np.radians(rng.normal(0.0, 0.05, size=3))
    mount = (
        _rot('z', math.radians(0.6) + jitter[0])
        @ _rot('y', math.radians(0.8) + jitter[1])
        @ _rot('x', math.radians(0.3) + jitter[2])
    )
    t = np.array([0.05, 0.95, 1.45]) + rng.normal(0.0, 0.01, size=3)
    Tr = np.concatenate([axes @ mount, t[:, None]], axis=1)
    R0 = _rot('y', math.radians(0.1)) @ _rot('x', math.radians(-0.15))
    return dict(P2=P2, R0_rect=R0, Tr_velo_to_cam=Tr)


def lidar_calibration(radar_calib: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """The calibration of the LiDAR folder: the radar's, with the LiDAR at :data:`LIDAR_ORIGIN`.

    A LiDAR point p is the radar-frame point p + origin, so ``Tr_velo_to_cam`` becomes
    ``[R | R @ origin + t]``.
    """
    tr = np.array(radar_calib['Tr_velo_to_cam'], dtype=np.float64)
    tr[:, 3] = tr[:, :3] @ np.asarray(LIDAR_ORIGIN) + tr[:, 3]
    return dict(
        P2=radar_calib['P2'].copy(), R0_rect=radar_calib['R0_rect'].copy(), Tr_velo_to_cam=tr
    )


def box_corners(
    center: Tuple[float, float, float], size: Tuple[float, float, float], heading: float
) -> np.ndarray:
    """(8, 3) corners of a bottom-centred box in the radar frame."""
    length, w, h = size
    local = np.array(
        [[sx * length / 2, sy * w / 2, sz * h] for sx in (-1, 1) for sy in (-1, 1) for sz in (0, 1)]
    )
    rot = _rot('z', heading)
    return local @ rot.T + np.asarray(center)


def kitti_labels(
    objects: List[SyntheticObject],
    lidar2cam: np.ndarray,
    P2: np.ndarray,
    image_shape: Tuple[int, int] = VOD_IMAGE_SHAPE,
) -> List[KittiObject]:
    """KITTI ``label_2`` records of radar-frame objects.

    The bottom centre and heading go through ``lidar2cam`` (R0_rect @ Tr_velo_to_cam); the
    image box is the P2 projection of the 8 corners clipped to the image
    (:func:`t2r_plugin.io.geometry.image_box_extent`,
    :func:`~t2r_plugin.io.geometry.clip_image_boxes`),
    ``truncated`` the share of that box outside the image, ``alpha = rotation_y - atan2(x, z)``
    and ``occluded`` (0/1/2) the share of the image box covered by nearer objects (<10 %,
    <50 %, more).
    """
    rot, trans = lidar2cam[:3, :3], lidar2cam[:3, 3]
    records = []
    for obj in objects:
        loc = rot @ np.asarray(obj.center) + trans
        direction = rot @ np.array([math.cos(obj.heading), math.sin(obj.heading), 0.0])
        ry = math.atan2(-direction[2], direction[0])
        corners = box_corners(obj.center, obj.size, obj.heading) @ rot.T + trans
        extent, _ = image_box_extent(corners[None], P2)
        x1, y1, x2, y2 = extent[0]
        full = max((x2 - x1) * (y2 - y1), 1e-6)
        cx1, cy1, cx2, cy2 = clip_image_boxes(extent, image_shape)[0]
        truncated = 1.0 - (cx2 - cx1) * (cy2 - cy1) / full
        length, w, h = obj.size
        records.append(
            KittiObject(
                name=obj.category,
                truncated=float(np.clip(truncated, 0.0, 1.0)),
                occluded=0,
                alpha=observation_angle(ry, float(loc[0]), float(loc[2])),
                bbox=[float(v) for v in (cx1, cy1, cx2, cy2)],
                dimensions=[h, w, length],
                location=loc.tolist(),
                rotation_y=wrap_angle(ry),
                score=1.0,
            )
        )
    depth = [r.location[2] for r in records]
    for i, rec in enumerate(records):
        x1, y1, x2, y2 = rec.bbox
        area = max((x2 - x1) * (y2 - y1), 1e-6)
        covered = 0.0
        for j, other in enumerate(records):
            if j == i or depth[j] >= depth[i]:
                continue
            ox1, oy1, ox2, oy2 = other.bbox
            iw, ih = min(x2, ox2) - max(x1, ox1), min(y2, oy2) - max(y1, oy1)
            if iw > 0 and ih > 0:
                covered += iw * ih / area
        rec.occluded = 0 if covered < 0.1 else (1 if covered < 0.5 else 2)
    return records


# --------------------------------------------------------------------------------------------
# scene layout


def _place_agent(rng: np.random.Generator, category: str) -> Tuple[float, float, float, float]:
    """(y, heading, speed, x_min) of an agent from its role on a straight road along +x."""
    spec = CLASS_SPECS[category]
    static = rng.random() < spec['p_static']
    speed = 0.0 if static else float(rng.uniform(*spec['speed']))
    u = rng.random()
    if category == 'Car':
        if static and u < 0.6:  # parked at the kerb
            y = float(rng.choice([-1, 1]) * rng.uniform(6.0, 7.5))
            heading = float(rng.choice([0.0, math.pi]) + rng.normal(0, 0.05))
        elif u < 0.75:  # in a lane: ego lane and right lane drive along +x, left lane is oncoming
            lane = rng.choice([-3.5, 0.0, 3.5])
            y = float(lane + rng.normal(0, 0.25))
            heading = float((math.pi if lane > 0 else 0.0) + rng.normal(0, 0.03))
        else:  # crossing at an intersection
            y = float(rng.uniform(-6.0, 6.0))
            heading = float(rng.choice([-1, 1]) * math.pi / 2 + rng.normal(0, 0.05))
    elif category == 'Cyclist':
        if u < 0.8:  # bike lanes, keeping right
            side = rng.choice([-1, 1])
            y = float(side * rng.uniform(2.3, 5.0))
            heading = float((math.pi if side > 0 else 0.0) + rng.normal(0, 0.08))
        else:
            y = float(rng.uniform(-6.0, 6.0))
            heading = float(rng.choice([-1, 1]) * math.pi / 2 + rng.normal(0, 0.1))
    else:
        if static:
            y = float(rng.choice([-1, 1]) * rng.uniform(2.0, 10.0))
            heading = float(rng.uniform(-math.pi, math.pi))
        elif u < 0.6:  # sidewalks
            y = float(rng.choice([-1, 1]) * rng.uniform(6.5, 10.0))
            heading = float(rng.choice([0.0, math.pi]) + rng.normal(0, 0.25))
        else:  # crossing the road
            y = float(rng.uniform(-6.0, 6.0))
            heading = float(rng.choice([-1, 1]) * math.pi / 2 + rng.normal(0, 0.2))
    x_min = max(3.0, abs(y) / math.tan(AGENT_MAX_AZIMUTH) + 1.0)
    return y, wrap_angle(heading), speed, x_min


def _layout(rng: np.random.Generator, num_agents: int, num_scans: int) -> List[SyntheticObject]:
    cats = list(CLASS_PROBS)
    probs = np.array([CLASS_PROBS[c] for c in cats])
    objects: List[SyntheticObject] = []
    for _ in range(num_agents):
        category = cats[rng.choice(len(cats), p=probs)]
        spec = CLASS_SPECS[category]
        size = tuple(float(rng.uniform(*spec[k])) for k in ('length', 'width', 'height'))
        radius = 0.5 * math.hypot(size[0], size[1])
        for _attempt in range(20):
            y, heading, speed, x_min = _place_agent(rng, category)
            if x_min > 47.0:
                continue
            x = float(rng.uniform(x_min, 48.0))
            # Where it was at the oldest scan: still in front of the radar, in its view.
            back = (num_scans - 1) * SCAN_PERIOD * speed
            x_old, y_old = x - back * math.cos(heading), y - back * math.sin(heading)
            if x_old < 2.0 + size[0] / 2 or abs(math.atan2(y_old, x_old)) > RADAR_HALF_FOV - 0.1:
                continue
            if all(
                math.hypot(x - o.center[0], y - o.center[1])
                > radius + 0.5 * math.hypot(o.size[0], o.size[1]) + 0.5
                for o in objects
            ):
                objects.append(
                    SyntheticObject(
                        category,
                        (x, y, GROUND_Z + float(rng.normal(0, 0.03))),
                        size,
                        heading,
                        (speed * math.cos(heading), speed * math.sin(heading)),
                    )
                )
                break
    return objects


# --------------------------------------------------------------------------------------------
# radar returns


def _radial(
    points: np.ndarray, sensor_x: np.ndarray, vel: np.ndarray, ego_speed: float
) -> Tuple[np.ndarray, np.ndarray]:
    """(v_r_compensated, v_r) of points (M, 3) with ground velocity ``vel`` (M, 2).

    Seen by a sensor at (sensor_x, 0, 0) moving at ``ego_speed`` along +x; positive = moving
    away.
    """
    rel = points.copy()
    rel[:, 0] -= sensor_x
    unit = rel / np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), 1e-6)
    v_comp = unit[:, 0] * vel[:, 0] + unit[:, 1] * vel[:, 1]
    return v_comp, v_comp - ego_speed * unit[:, 0]


def _object_points(
    rng: np.random.Generator,
    obj: SyntheticObject,
    num_points: int,
    num_scans: int,
    ego_speed: float,
) -> np.ndarray:
    """(M, 7) returns of one object around its visible side faces, over the scans."""
    spec = CLASS_SPECS[obj.category]
    length, w, h = obj.size
    scan = rng.integers(0, num_scans, size=num_points)
    vel = np.asarray(obj.velocity)
    centers = np.asarray(obj.center[:2])[None] - scan[:, None] * SCAN_PERIOD * vel[None]
    sensor_x = -ego_speed * SCAN_PERIOD * scan
    e_l = np.array([math.cos(obj.heading), math.sin(obj.heading)])
    e_w = np.array([-e_l[1], e_l[0]])
    # Faces: +length, -length, +w, -w (outward normal, half extent along it, face length).
    normals = np.stack([e_l, -e_l, e_w, -e_w])
    half = np.array([length / 2, length / 2, w / 2, w / 2])
    face_len = np.array([w, w, length, length])
    to_face = centers[:, None, :] + normals[None] * half[None, :, None]
    to_face[..., 0] -= sensor_x[:, None]
    dist = np.maximum(np.linalg.norm(to_face, axis=2), 1e-6)
    facing = -(to_face * normals[None]).sum(axis=2) / dist  # > 0 when visible
    weights = np.clip(facing, 0.0, None) * face_len[None]
    weights /= np.maximum(weights.sum(axis=1, keepdims=True), 1e-9)
    face = (weights.cumsum(axis=1) < rng.random((num_points, 1))).sum(axis=1).clip(0, 3)
    depth_in = rng.uniform(0.02, 0.15, size=num_points) * np.where(face < 2, length, w)
    along = rng.uniform(-0.45, 0.45, size=num_points) * face_len[face]
    u_l = np.where(face < 2, np.where(face == 0, 1, -1) * (length / 2 - depth_in), along)
    u_w = np.where(face < 2, along, np.where(face == 2, 1, -1) * (w / 2 - depth_in))
    u_l = np.clip(u_l + rng.normal(0, 0.03, num_points), -0.48 * length, 0.48 * length)
    u_w = np.clip(u_w + rng.normal(0, 0.03, num_points), -0.48 * w, 0.48 * w)
    xy = centers + u_l[:, None] * e_l + u_w[:, None] * e_w
    z = obj.center[2] + h * rng.beta(2.0, 2.5, size=num_points).clip(0.03, 0.97)
    xyz = np.concatenate([xy, z[:, None]], axis=1)
    v_comp, v_rel = _radial(xyz, sensor_x, np.broadcast_to(vel, (num_points, 2)), ego_speed)
    moving = float(np.hypot(*vel) > 0.1)
    noise = rng.normal(0, 0.05, num_points) + moving * rng.normal(0, spec['doppler'], num_points)
    rcs_mean, rcs_std = spec['rcs']
    rcs = rcs_mean + rng.normal(0, 2.0) + rng.normal(0, rcs_std, num_points)
    return np.column_stack([xyz, rcs, v_rel + noise, v_comp + noise, -scan.astype(np.float64)])


def _static_points(
    rng: np.random.Generator,
    xyz: np.ndarray,
    scan: np.ndarray,
    rcs: np.ndarray,
    ego_speed: float,
    v_comp: Optional[np.ndarray] = None,
) -> np.ndarray:
    sensor_x = -ego_speed * SCAN_PERIOD * scan
    zeros = np.zeros((len(xyz), 2))
    comp, rel = _radial(xyz, sensor_x, zeros, ego_speed)
    if v_comp is not None:  # ghosts carry a spurious velocity
        comp, rel = comp + v_comp, rel + v_comp
    noise = rng.normal(0, 0.08, len(xyz))
    return np.column_stack([xyz, rcs, rel + noise, comp + noise, -scan.astype(np.float64)])


def _clutter(rng: np.random.Generator, num_scans: int, ego_speed: float) -> np.ndarray:
    """Road returns, facades, poles and ghosts over ``num_scans`` scans, (M, 7)."""
    parts = []
    # Road surface and small debris, uniform in the field of view.
    n = rng.poisson(20 * num_scans)
    rng_ = np.sqrt(rng.uniform(2.0**2, RADAR_MAX_RANGE**2, n))
    az = rng.uniform(-RADAR_HALF_FOV, RADAR_HALF_FOV, n)
    xyz = np.column_stack([rng_ * np.cos(az), rng_ * np.sin(az), GROUND_Z + rng.normal(0, 0.15, n)])
    parts.append(
        _static_points(
            rng, xyz, rng.integers(0, num_scans, n), rng.normal(-10.0, 6.0, n), ego_speed
        )
    )
    # Facades on both sides of the road.
    for side in (-1, 1):
        y_wall = side * rng.uniform(9.0, 14.0)
        n = rng.poisson(15 * num_scans)
        x = rng.uniform(abs(y_wall) / math.tan(RADAR_HALF_FOV), RADAR_MAX_RANGE, n)
        xyz = np.column_stack([x, y_wall + rng.normal(0, 0.2, n), rng.uniform(-0.7, 3.0, n)])
        parts.append(
            _static_points(
                rng, xyz, rng.integers(0, num_scans, n), rng.normal(5.0, 8.0, n), ego_speed
            )
        )
    # Poles and signs: strong, compact reflectors.
    for _ in range(rng.integers(3, 9)):
        px = rng.uniform(4.0, RADAR_MAX_RANGE)
        py = rng.choice([-1, 1]) * rng.uniform(4.5, 9.0)
        if abs(math.atan2(py, px)) > RADAR_HALF_FOV:
            continue
        n = rng.poisson(1.5 * num_scans)
        xyz = np.column_stack(
            [px + rng.normal(0, 0.1, n), py + rng.normal(0, 0.1, n), rng.uniform(-0.7, 2.5, n)]
        )
        parts.append(
            _static_points(
                rng, xyz, rng.integers(0, num_scans, n), rng.normal(12.0, 5.0, n), ego_speed
            )
        )
    # Multipath ghosts with spurious Doppler.
    n = rng.poisson(2 * num_scans)
    rng_ = rng.uniform(5.0, RADAR_MAX_RANGE, n)
    az = rng.uniform(-RADAR_HALF_FOV, RADAR_HALF_FOV, n)
    xyz = np.column_stack([rng_ * np.cos(az), rng_ * np.sin(az), rng.uniform(-1.0, 3.0, n)])
    parts.append(
        _static_points(
            rng,
            xyz,
            rng.integers(0, num_scans, n),
            rng.normal(-12.0, 4.0, n),
            ego_speed,
            v_comp=rng.normal(0, 3.0, n),
        )
    )
    clutter = np.concatenate(parts, axis=0)
    # The radar only reports returns inside its field of view.
    in_fov = (np.abs(np.arctan2(clutter[:, 1], clutter[:, 0])) <= RADAR_HALF_FOV) & (
        np.hypot(clutter[:, 0], clutter[:, 1]) <= RADAR_MAX_RANGE
    )
    return clutter[in_fov]


def _inside_any(points: np.ndarray, objects: List[SyntheticObject], pad: float) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    for obj in objects:
        length, w, h = obj.size
        d = points[:, :2] - np.asarray(obj.center[:2])
        c, s = math.cos(obj.heading), math.sin(obj.heading)
        lx, ly = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
        dz = points[:, 2] - obj.center[2]
        inside |= (
            (np.abs(lx) <= length / 2 + pad)
            & (np.abs(ly) <= w / 2 + pad)
            & (dz >= -pad)
            & (dz <= h + pad)
        )
    return inside


# --------------------------------------------------------------------------------------------
# prompts


#: How the generator chooses a frame's prompts (see :func:`synthesize_frame`).
PROMPT_SAMPLINGS = ('random', 'contrastive')


def _frame_prompts(
    rng: np.random.Generator,
    objects: List[SyntheticObject],
    num_prompts: int,
    max_tries: int = 80,
    sampling: str = 'random',
) -> List[SyntheticPrompt]:
    kin = [o.kinematics for o in objects]
    prompts: List[SyntheticPrompt] = []
    seen = set()

    def add(query: GroundingQuery) -> bool:
        if not all(query.is_clear(o) for o in kin):
            return False
        referents = referents_of(query, kin)
        key = tuple(referents)
        if not referents or key in seen:
            return False
        seen.add(key)
        num_in_class = sum(o.category == query.category for o in kin)
        text = render_query(query, len(referents), rng, num_in_class=num_in_class)
        prompts.append(SyntheticPrompt(text, query, referents, query.tags()))
        return True

    if sampling == 'contrastive':
        # Queries whose every constraint excludes an object of the class, each followed by its
        # counterfactuals (one attribute set to its opposite) where those refer to something:
        # the model sees, in one frame, the same class asked on the left and on the right.
        for _ in range(max_tries):
            if len(prompts) >= num_prompts or not kin:
                break
            anchor = kin[rng.integers(len(kin))]
            query = sample_query(rng, anchor)
            if not query.matches(anchor) or not constraints_all_matter(query, kin):
                continue
            if not add(query):
                continue
            for partner in counterfactuals(query):
                if len(prompts) < num_prompts:
                    add(partner)
    for _ in range(max_tries):
        if len(prompts) >= num_prompts or not kin:
            break
        anchor = kin[rng.integers(len(kin))]
        query = sample_query(rng, anchor)
        if not query.matches(anchor):
            continue
        add(query)
    if not prompts and kin:
        # A class-only query has no boundary, so every scene with an agent gets a prompt.
        query = GroundingQuery(kin[0].category)
        referents = referents_of(query, kin)
        text = render_query(query, len(referents), rng, num_in_class=len(referents))
        prompts.append(SyntheticPrompt(text, query, referents, query.tags()))
    return prompts


# --------------------------------------------------------------------------------------------
# frames


def _lidar_points(
    rng: np.random.Generator, objects: List[SyntheticObject]
) -> Tuple[np.ndarray, np.ndarray]:
    """LiDAR-like points of a scene and the object index of each point (-1: background).

    Returns ``((M, 4) x, y, z, reflectance in the LiDAR frame, (M,) int32 owner)``: one
    360-degree scan from :data:`LIDAR_ORIGIN` at the current time, with object surfaces facing
    the sensor and their roofs (points per m^2 falling off with range squared), the ground
    (uniform in range: denser near the sensor, as a spinning LiDAR's rings are) and building
    facades.
    """
    origin = np.asarray(LIDAR_ORIGIN)
    chunks, owners = [], []
    for i, obj in enumerate(objects):
        length, w, h = obj.size
        rel = np.asarray(obj.center) - origin
        dist = max(math.hypot(rel[0], rel[1]), 1.0)
        area = 0.7 * h * (length + w) + 0.3 * length * w
        n = int(np.clip(rng.poisson(LIDAR_DENSITY * area / dist**2), 3, 3000))
        sides = _object_points(rng, obj, n, 1, 0.0)[:, :3]
        m = max(1, n // 5)  # the roof, seen from above
        e_l = np.array([math.cos(obj.heading), math.sin(obj.heading)])
        e_w = np.array([-e_l[1], e_l[0]])
        u = rng.uniform(-0.45, 0.45, size=(m, 2)) * np.array([length, w])
        top = np.column_stack(
            [
                np.asarray(obj.center[:2]) + u[:, :1] * e_l + u[:, 1:] * e_w,
                np.full(m, obj.center[2] + 0.98 * h),
            ]
        )
        xyz = np.concatenate([sides, top])
        mean = {'Car': 0.35, 'Cyclist': 0.25}.get(obj.category, 0.15)
        refl = np.clip(rng.normal(mean, 0.1, len(xyz)), 0.0, 1.0)
        chunks.append(np.column_stack([xyz, refl]))
        owners.append(np.full(len(xyz), i, dtype=np.int32))
    # Ground: uniform in range (a spinning LiDAR's rings are denser near the sensor).
    n = LIDAR_GROUND_POINTS
    dist = rng.uniform(3.0, LIDAR_MAX_RANGE, n)
    az = rng.uniform(-math.pi, math.pi, n)
    ground = np.column_stack(
        [
            origin[0] + dist * np.cos(az),
            dist * np.sin(az),
            GROUND_Z + rng.normal(0, 0.03, n),
            rng.uniform(0.02, 0.2, n),
        ]
    )
    walls = []
    for side in (-1, 1):
        n = LIDAR_FACADE_POINTS
        walls.append(
            np.column_stack(
                [
                    rng.uniform(-30.0, LIDAR_MAX_RANGE, n),
                    side * rng.uniform(9.0, 14.0) + rng.normal(0, 0.05, n),
                    rng.uniform(GROUND_Z, 6.0, n),
                    rng.uniform(0.1, 0.6, n),
                ]
            )
        )
    clutter = np.concatenate([ground] + walls)
    clutter = clutter[~_inside_any(clutter[:, :3], objects, pad=0.2)]
    chunks.append(clutter)
    owners.append(np.full(len(clutter), -1, dtype=np.int32))
    points = np.concatenate(chunks)
    owner = np.concatenate(owners)
    points[:, :3] -= origin
    keep = np.hypot(points[:, 0], points[:, 1]) <= LIDAR_MAX_RANGE
    order = rng.permutation(int(keep.sum()))
    return points[keep][order].astype(np.float32), owner[keep][order]


def synthesize_frame(
    frame_index: int,
    seed: int = 0,
    sensor: str = 'radar_5frames',
    prompts_per_frame: int = 3,
    prompt_sampling: str = 'random',
) -> SyntheticFrame:
    """Build one synthetic frame (deterministic for ``(seed, frame_index)``).

    Args:
        frame_index: Frame number; the id is its 5-digit form.
        seed: Dataset seed.
        sensor: Sensor folder (``radar``: 1 scan, ``radar_3_scans``: 3, ``radar_5frames`` /
            ``radar_5_scans``: 5, ``lidar``: LiDAR-like points). The scene, its labels and
            prompts are the same for every sensor.
        prompts_per_frame: Prompts to write (fewer when the scene has fewer distinct
            referent sets).
        prompt_sampling: ``'random'``: queries built around random objects (most of them
            can be answered by the class alone); ``'contrastive'``: first queries whose every
            constraint excludes an object of the class, each followed by its counterfactuals
            (:func:`~t2r_plugin.datasets.synthetic.grammar.counterfactuals`) where they refer
            to something, then random ones up to ``prompts_per_frame``. The scene's objects
            are the same in both modes; its points are not (the modes draw differently).

    Returns:
        The :class:`SyntheticFrame`.
    """
    if prompt_sampling not in PROMPT_SAMPLINGS:
        raise InvalidInputError(
            f'prompt_sampling must be one of {PROMPT_SAMPLINGS}, got {prompt_sampling!r}'
        )
    if sensor not in SENSOR_NUM_SCANS and sensor != 'lidar':
        raise InvalidInputError(
            f'unknown synthetic sensor {sensor!r}; expected one of '
            f'{sorted(SENSOR_NUM_SCANS) + ["lidar"]}'
        )
    num_scans = SENSOR_NUM_SCANS.get(sensor, 1)
    rng = np.random.default_rng([seed, frame_index])
    calib = vod_like_calibration(rng)
    ego_speed = 0.0 if rng.random() < 0.3 else float(rng.uniform(2.0, 10.0))
    objects = _layout(rng, int(rng.integers(3, 9)), LAYOUT_SCANS)
    prompts = _frame_prompts(rng, objects, prompts_per_frame, sampling=prompt_sampling)
    labels = kitti_labels(objects, calib_to_matrices(calib)['lidar2cam'], calib['P2'])
    if sensor == 'lidar':
        points, owner = _lidar_points(np.random.default_rng([seed, frame_index, 1]), objects)
        calib, origin = lidar_calibration(calib), LIDAR_ORIGIN
    else:
        points, owner = _radar_points(rng, objects, num_scans, ego_speed)
        origin = (0.0, 0.0, 0.0)
    return SyntheticFrame(
        frame_id=f'{frame_index:05d}',
        points=points,
        point_owner=owner,
        objects=objects,
        labels=labels,
        calib=calib,
        prompts=prompts,
        ego_speed=ego_speed,
        num_scans=num_scans,
        sensor=sensor,
        sensor_origin=origin,
    )


def _radar_points(
    rng: np.random.Generator, objects: List[SyntheticObject], num_scans: int, ego_speed: float
) -> Tuple[np.ndarray, np.ndarray]:
    """Radar returns of a scene over ``num_scans`` scans and the object index of each point.

    Returns ``((M, 7) float32 points, (M,) int32 owner, -1 for clutter and ghosts)``, shuffled
    (radar files are not grouped by object).
    """
    chunks, owners = [], []
    for i, obj in enumerate(objects):
        mean = CLASS_SPECS[obj.category]['points'][num_scans]
        rng_m = math.hypot(obj.center[0], obj.center[1])
        gain = RANGE_GAIN * CLASS_SPECS[obj.category].get('gain', 1.0)
        n = max(1, int(rng.poisson(mean * gain * math.exp(-rng_m / RANGE_DECAY))))
        chunks.append(_object_points(rng, obj, n, num_scans, ego_speed))
        owners.append(np.full(n, i, dtype=np.int32))
    clutter = _clutter(rng, num_scans, ego_speed)
    clutter = clutter[~_inside_any(clutter, objects, pad=0.3)]
    chunks.append(clutter)
    owners.append(np.full(len(clutter), -1, dtype=np.int32))
    points = np.concatenate(chunks, axis=0).astype(np.float32)
    owner = np.concatenate(owners)
    order = rng.permutation(len(points))
    return points[order], owner[order]
