"""Points in boxes and calibration matrices, computed independently of mmdet3d and of our
KITTI reader (for checks of transforms and converters)."""

import numpy as np


def inside(points, boxes, margin=0.0):
    """(N, M) bool: point n inside bottom-centred box m (shrunk by ``margin`` m)."""
    xyz = np.asarray(points[:, :3], dtype=np.float64)
    b = np.asarray(boxes, dtype=np.float64)
    d = xyz[:, None, :] - b[None, :, :3]
    c, s = np.cos(-b[:, 6]), np.sin(-b[:, 6])
    lx = d[..., 0] * c - d[..., 1] * s
    ly = d[..., 0] * s + d[..., 1] * c
    return (
        (np.abs(lx) <= b[:, 3] / 2 - margin)
        & (np.abs(ly) <= b[:, 4] / 2 - margin)
        & (d[..., 2] >= margin)
        & (d[..., 2] <= b[:, 5] - margin)
    )


def calib_matrix(path):
    """R0_rect @ Tr_velo_to_cam (4 x 4), parsed from the calib file's text here (not by
    t2r_plugin.io.kitti)."""
    rows = {}
    for line in open(path):
        if ':' in line:
            key, values = line.split(':', 1)
            rows[key.strip()] = np.array(values.split(), dtype=np.float64)
    r0, tr = np.eye(4), np.eye(4)
    r0[:3, :3] = rows['R0_rect'].reshape(3, 3)
    tr[:3, :4] = rows['Tr_velo_to_cam'].reshape(3, 4)
    return r0 @ tr


#: Columns of the two sensors' clouds in the multi-sensor tests.
LIDAR_COLUMNS = ['x', 'y', 'z', 'reflectance']
RADAR_COLUMNS = ['x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time']


def lidar_radar_pipeline(meta_keys=None):
    """Load both sensors in the LiDAR frame, the boxes, and pack them (``points_radar``)."""
    sensors = dict(
        lidar=dict(use_features=LIDAR_COLUMNS),
        radar=dict(folder='radar_5frames', use_features=RADAR_COLUMNS),
    )
    pack = dict(
        type='PackMultiSensorInputs',
        keys=['points', 'points_radar', 'gt_bboxes_3d', 'gt_labels_3d'],
    )
    if meta_keys is not None:
        pack['meta_keys'] = tuple(meta_keys)
    return [
        dict(type='LoadMultiSensorPoints', sensors=sensors, points_sensor='lidar'),
        dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
        pack,
    ]
