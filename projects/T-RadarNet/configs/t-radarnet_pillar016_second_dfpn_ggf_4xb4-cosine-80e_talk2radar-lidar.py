# T-RadarNet on the VoD LiDAR (x, y, z, reflectance): the Radar5 config on the `lidar` points,
# with N = 32 points per pillar (paper). The info files follow the sensor folder, the first
# transform of both pipelines and the pillar encoder the point features.
_base_ = ['./t-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py']

sensor = 'lidar'
info_prefix = sensor + '/'
point_features = ['x', 'y', 'z', 'reflectance']
num_point_features = len(point_features)
load_points = dict(_base_.load_points, use_features=point_features)
train_pipeline = [
    load_points if t['type'] == 'LoadTalk2RadarPoints' else t for t in _base_.train_pipeline
]
test_pipeline = eval_pipeline = [
    load_points if t['type'] == 'LoadTalk2RadarPoints' else t for t in _base_.test_pipeline
]
train_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'talk2radar_infos_train.pkl', pipeline=train_pipeline)
)
val_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'talk2radar_infos_val.pkl', pipeline=test_pipeline)
)
test_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'talk2radar_infos_val.pkl', pipeline=test_pipeline)
)

model = dict(
    data_preprocessor=dict(voxel_layer=dict(max_num_points=32)),
    pts_voxel_encoder=dict(in_channels=num_point_features),
)
