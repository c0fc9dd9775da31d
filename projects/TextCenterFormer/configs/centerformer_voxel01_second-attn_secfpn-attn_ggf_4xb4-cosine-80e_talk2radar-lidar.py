# CenterFormer + GGF on the Talk2Radar LiDAR points (x, y, z, reflectance): the Radar5 config
# with the `lidar` sensor folder, its info files and 4 point features.
_base_ = ['./centerformer_voxel01_second-attn_secfpn-attn_ggf_4xb4-cosine-80e_talk2radar-radar5.py']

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

model = dict(middle_encoder=dict(in_channels=num_point_features))
