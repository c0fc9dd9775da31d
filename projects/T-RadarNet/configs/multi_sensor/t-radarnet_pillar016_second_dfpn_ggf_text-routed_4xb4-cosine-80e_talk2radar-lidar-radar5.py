# T-RadarNet on LiDAR + Radar5 (issue 21): the paper's Radar5 T-RadarNet with a LiDAR pillar
# branch added and the two BEV maps merged by a text-routed sensor fusion (softmax sensor
# weights per sample from the prompt and per BEV cell from the features) before SECOND, GGF,
# the Deformable FPN and the CenterPoint head.
#
# Data: `t2r create-data --root data/talk2radar --sensors radar_5frames,lidar
#        --out data/talk2radar/lidar-radar5`: one sample per (frame, prompt) with both clouds;
# the boxes are in the LiDAR frame and the loader moves the radar points there.
# The radar is the model's reference branch (`points`, the stock pts_voxel_encoder /
# pts_middle_encoder: a Radar5 T-RadarNet checkpoint's branch loads), the LiDAR comes as
# `points_lidar` (MultiSensorDataPreprocessor voxelizes it on the same 0.16 m grid, N = 32 as
# the paper's LiDAR setting). Sensor dropout (10 % per sensor, never both) trains the model to
# answer with either sensor alone; every prediction says in metainfo['sensors_used'] which it
# used. No figure of this model is measured yet.
_base_ = ['../t-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py']

info_prefix = 'lidar-radar5/'
# The sensor folder whose frame the boxes are in (create-data --reference-sensor; lidar is its
# default): the inferencer (t2r infer --points SENSOR=FILE) moves every other sensor there.
frame_sensor = 'lidar'
point_cloud_range = _base_.point_cloud_range
radar_features = _base_.point_features
lidar_features = ['x', 'y', 'z', 'reflectance']
sensors = dict(
    radar=dict(folder='radar_5frames', use_features=radar_features),
    lidar=dict(folder='lidar', use_features=lidar_features),
)
load_points = dict(
    type='LoadMultiSensorPoints',
    sensors=sensors,
    points_sensor='radar',
    backend_args=_base_.backend_args,
)
# sensors: every cloud's file and frame change, for the pictures (Talk2RadarVisualizer)
meta_keys = (*_base_.meta_keys, 'sensor_point_counts', 'sensors')
point_keys = ['points', 'points_lidar']
# The base's augmentations (prompt-aware flip, range filter, shuffle) on both clouds at once.
joint = [
    t
    for t in _base_.train_pipeline
    if t['type'] in ('PromptAwareRandomFlip3D', 'PointsRangeFilter', 'PointShuffle')
]
object_filter = [t for t in _base_.train_pipeline if t['type'] == 'ObjectRangeFilter']
train_pipeline = [
    load_points,
    dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
    dict(type='MultiSensorAugment', transforms=joint),
    *object_filter,
    dict(
        type='PackMultiSensorInputs',
        keys=[*point_keys, 'gt_bboxes_3d', 'gt_labels_3d'],
        meta_keys=meta_keys,
    ),
]
test_pipeline = [
    # at inference a sample may lack a sensor: the model answers with the other one
    dict(load_points, allow_missing=True),
    dict(
        type='MultiSensorAugment',
        transforms=[dict(type='PointsRangeFilter', point_cloud_range=point_cloud_range)],
    ),
    dict(type='PackMultiSensorInputs', keys=point_keys, meta_keys=meta_keys),
]
eval_pipeline = test_pipeline
train_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'talk2radar_infos_train.pkl', pipeline=train_pipeline)
)
val_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'talk2radar_infos_val.pkl', pipeline=test_pipeline)
)
test_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'talk2radar_infos_val.pkl', pipeline=test_pipeline)
)

voxel_size = _base_.voxel_size
model = dict(
    type='MultiSensorTextConditioned3DDetector',
    data_preprocessor=dict(
        type='MultiSensorDataPreprocessor',
        sensor_voxel_layers=dict(
            lidar=dict(
                max_num_points=32,
                point_cloud_range=point_cloud_range,
                voxel_size=voxel_size,
                max_voxels=(16000, 40000),
            )
        ),
    ),
    reference_sensor='radar',
    sensors=dict(
        lidar=dict(
            voxel_encoder=dict(_base_.model.pts_voxel_encoder, in_channels=len(lidar_features)),
            middle_encoder=_base_.model.pts_middle_encoder,
        )
    ),
    sensor_fusion=dict(type='TextRoutedSensorFusion'),
    sensor_dropout=0.1,
)
