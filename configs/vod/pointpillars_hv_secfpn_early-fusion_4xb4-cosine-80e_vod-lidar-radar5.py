# PointPillars on the VoD LiDAR and 5-scan radar together, early fusion (the plain-detection
# baseline of issue 21): one cloud of both sensors into the stock single-branch PointPillars of
# the LiDAR config. Columns: x, y, z, the radar's RCS, v_r, v_r_compensated, time, the LiDAR's
# reflectance (0 for the other sensor's points), one flag per sensor (is_radar, is_lidar): 10
# features; N = 32 points per pillar as the LiDAR config.
# Data: `t2r create-data --root data/view_of_delft --sensors radar_5frames,lidar --no-prompts
#        --out data/view_of_delft/lidar-radar5` (one sample per frame with both clouds; boxes in
# the LiDAR frame, the loader moves the radar points there).
_base_ = ['./pointpillars_hv_secfpn_4xb4-cosine-80e_vod-lidar.py']

info_prefix = 'lidar-radar5/'
# The sensor folder whose frame the boxes are in (create-data --reference-sensor; lidar is its
# default): the inferencer (t2r infer --points SENSOR=FILE) moves every other sensor there.
frame_sensor = 'lidar'
radar_features = ['x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time']
sensors = dict(
    radar=dict(folder='radar_5frames', use_features=radar_features),
    lidar=dict(folder='lidar', use_features=_base_.point_features),
)
num_point_features = len(radar_features) + 1 + len(sensors)
load_points = dict(
    type='LoadMultiSensorPoints',
    sensors=sensors,
    early_fusion=True,
    backend_args=_base_.backend_args,
)
# sensors: every cloud's file and frame change, for the pictures (the radar by velocity, the
# LiDAR grey)
meta_keys = (*_base_.meta_keys, 'sensor_point_counts', 'sensors')


def _fused(pipeline, loader):
    return [
        loader
        if t['type'] == 'LoadTalk2RadarPoints'
        else dict(t, meta_keys=meta_keys)
        if t['type'] == 'Pack3DDetInputs'
        else t
        for t in pipeline
    ]


train_pipeline = _fused(_base_.train_pipeline, load_points)
# at inference a frame may lack a sensor's file: the cloud then holds the other sensor only
test_pipeline = eval_pipeline = _fused(_base_.test_pipeline, dict(load_points, allow_missing=True))
train_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'vod_infos_train.pkl', pipeline=train_pipeline)
)
val_dataloader = dict(
    dataset=dict(ann_file=info_prefix + 'vod_infos_val.pkl', pipeline=test_pipeline)
)
test_dataloader = val_dataloader

model = dict(voxel_encoder=dict(in_channels=num_point_features))
