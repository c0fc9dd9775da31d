# T-RadarNet on LiDAR + Radar5, early fusion (the baseline of the multi-sensor configs): one
# cloud of both sensors into the stock single-branch T-RadarNet. Columns: x, y, z, the radar's
# RCS, v_r, v_r_compensated, time, the LiDAR's reflectance (0 for the other sensor's points),
# and one flag per sensor (is_radar, is_lidar): 10 features. Pillars hold up to 32 points (the
# paper's LiDAR setting). Data as the text-routed config: `t2r create-data --sensors
# radar_5frames,lidar --out data/talk2radar/lidar-radar5` (boxes in the LiDAR frame).
_base_ = ['../t-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py']

info_prefix = 'lidar-radar5/'
# The sensor folder whose frame the boxes are in (create-data --reference-sensor; lidar is its
# default): the inferencer (t2r infer --points SENSOR=FILE) moves every other sensor there.
frame_sensor = 'lidar'
sensors = dict(
    radar=dict(folder='radar_5frames', use_features=_base_.point_features),
    lidar=dict(folder='lidar', use_features=['x', 'y', 'z', 'reflectance']),
)
num_point_features = 3 + 4 + 1 + 2
load_points = dict(
    type='LoadMultiSensorPoints',
    sensors=sensors,
    early_fusion=True,
    backend_args=_base_.backend_args,
)
# sensors: every cloud's file and frame change, for the pictures: Talk2RadarVisualizer draws
# the radar by velocity and the LiDAR grey, where mmdet3d's visualization hook reads only the
# sample's own point file (the LiDAR's)
meta_keys = (*_base_.meta_keys, 'sensor_point_counts', 'sensors')
train_pipeline = [
    load_points,
    *_base_.train_pipeline[1:-1],
    dict(_base_.train_pipeline[-1], meta_keys=meta_keys),
]
test_pipeline = eval_pipeline = [
    load_points,
    *_base_.test_pipeline[1:-1],
    dict(_base_.test_pipeline[-1], meta_keys=meta_keys),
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
