"""The multi-sensor T-RadarNet under test: the demo T-RadarNet with a LiDAR pillar branch."""

import copy

import torch

from t2r_plugin.testing import crop_point_cloud_range, load_config, synthetic_frame
from tests import REPO
from tests.models._text_detectors import PROMPTS

DEMO = REPO / (
    'configs/demo/'
    't-radarnet_pillar032_second_dfpn_ggf_minilm_1xb4-cosine-400iter_talk2radar-radar5.py'
)
CROP = (0.0, -6.4, 12.8, 6.4)  # 40 x 40 pillars of 0.32 m
LIDAR_FEATURES = 4
RADAR_FEATURES = 7


def multi_sensor_model_cfg(fusion_type: str, sensor_dropout=0.0, lidar_voxels: bool = False):
    """The cropped demo T-RadarNet made multi-sensor: radar (stock branch) + LiDAR pillars.

    Args:
        fusion_type: ``'TextRoutedSensorFusion'`` or ``'ConcatConvSensorFusion'``.
        sensor_dropout: The model's ``sensor_dropout``.
        lidar_voxels: Give the LiDAR branch sparse voxels (HardSimpleVFE + SparseEncoder to
            the same BEV grid) instead of pillars.
    """
    cfg = load_config(DEMO)
    model = cfg.model
    pcr = crop_point_cloud_range(model, CROP, fast_test=True)
    vl = model.data_preprocessor.voxel_layer
    model.type = 'MultiSensorTextConditioned3DDetector'
    model.data_preprocessor.type = 'MultiSensorDataPreprocessor'
    bev_channels = model.pts_middle_encoder.in_channels
    if lidar_voxels:
        voxel = [vl.voxel_size[0] / 8, vl.voxel_size[1] / 8, 0.125]  # 41 z cells, as SECOND
        nx, ny = (round((pcr[i + 3] - pcr[i]) / voxel[i]) for i in range(2))
        nz = round((pcr[5] - pcr[2]) / voxel[2])
        layer = dict(
            max_num_points=5, point_cloud_range=pcr, voxel_size=voxel, max_voxels=(20000, 20000)
        )
        branch = dict(
            voxel_encoder=dict(type='HardSimpleVFE', num_features=LIDAR_FEATURES),
            # SECOND's sparse encoder: stride 8 in x / y brings the 0.04 m voxels to the pillar
            # grid; its BEV map has output_channels * 2 channels (two z cells left)
            middle_encoder=dict(
                type='SparseEncoder',
                in_channels=LIDAR_FEATURES,
                sparse_shape=[nz + 1, ny, nx],
                output_channels=16,
                base_channels=8,
                order=('conv', 'norm', 'act'),
                encoder_channels=((8,), (8, 8, 8), (16, 16, 16), (16, 16)),
                encoder_paddings=((1,), (1, 1, 1), (1, 1, 1), ((0, 1, 1), 1, 1)),
            ),
        )
    else:
        layer = copy.deepcopy(dict(vl))
        branch = dict(
            voxel_encoder=dict(copy.deepcopy(model.pts_voxel_encoder), in_channels=LIDAR_FEATURES),
            middle_encoder=copy.deepcopy(model.pts_middle_encoder),
        )
    model.data_preprocessor.sensor_voxel_layers = dict(lidar=layer)
    model.sensors = dict(lidar=branch)
    model.reference_sensor = 'radar'
    model.sensor_dropout = sensor_dropout
    model.sensor_fusion = dict(type=fusion_type)
    if lidar_voxels:
        model.sensor_fusion.in_channels = [bev_channels, 16 * 2]
    return cfg, pcr


def multi_sensor_frame(pcr, seed=0, prompt=None, lidar=True, radar=True):
    """One frame of both sensors: radar (N, 7) and LiDAR (N, 4) clouds on the same box."""
    prompt = prompt or PROMPTS[seed % len(PROMPTS)]
    radar_pts, sample = synthetic_frame(pcr, RADAR_FEATURES, prompt=prompt, seed=seed, label=2)
    lidar_pts, _ = synthetic_frame(
        pcr, LIDAR_FEATURES, prompt=prompt, seed=seed + 100, label=2, num_points=1500
    )
    if not radar:
        radar_pts = radar_pts[:0]
    if not lidar:
        lidar_pts = lidar_pts[:0]
    return radar_pts, lidar_pts, sample


def batch(frames, with_lidar_key=True):
    inputs = dict(points=[r for r, _, _ in frames])
    if with_lidar_key:
        inputs['points_lidar'] = [lid for _, lid, _ in frames]
    return dict(inputs=inputs, data_samples=[s for _, _, s in frames])


def clone_batch(data):
    return dict(
        inputs={k: [t.clone() for t in v] for k, v in data['inputs'].items()},
        data_samples=[s.clone() for s in data['data_samples']],
    )


__all__ = ['multi_sensor_model_cfg', 'multi_sensor_frame', 'batch', 'clone_batch', 'torch']
