# PointPillars on the VoD LiDAR (x, y, z, reflectance): the radar config on the `lidar` points
# with the stock N = 32 points per pillar ("stock PointPillars with the detection range
# changed"). The info files follow the sensor folder, the first transform of both pipelines
# and the pillar encoder the point features.
_base_ = ['./pointpillars_hv_secfpn_4xb4-cosine-80e_vod-radar5.py']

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
    dataset=dict(ann_file=info_prefix + 'vod_infos_train.pkl', pipeline=train_pipeline)
)
val_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'vod_infos_val.pkl', pipeline=test_pipeline)
)
test_dataloader = val_dataloader

model = dict(
    data_preprocessor=dict(voxel_layer=dict(max_num_points=32)),
    voxel_encoder=dict(in_channels=num_point_features),
)
