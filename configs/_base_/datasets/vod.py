# View-of-Delft 3D detection (every annotated object, no prompts): the dataset base of
# configs/vod/. The VoD authors' radar baseline settings (devkit PP-Radar.md, OpenPCDet):
# 5-scan radar, range [0, -25.6, -3, 51.2, 25.6, 2], 7 point features, points restricted to
# the camera field of view, flips along x and world scaling 0.95-1.05 as the only
# augmentations. Evaluated with the official VoD protocol (`VoDMetric`: EAA and DCA).
#
# Another sensor changes `sensor`, `info_prefix` and `point_features`, the info paths and the
# first transform of both pipelines (configs/vod/*_vod-lidar.py is the example).
#
# Data: `t2r create-data --root data/vod --sensor radar_5frames --out data/vod/radar_5frames
#        --no-prompts` (or `t2r synth --no-prompts` first for synthetic data).
#
# The plugin, the runner, the loaders' settings, `data_root` (one key points every config at
# the data: `--cfg-options data_root=DIR`) and the visualizer: `common.py`.
_base_ = ['./common.py']

dataset_type = 'VoDDataset'
data_root = 'data/vod/'
sensor = 'radar_5frames'  # the VoD folder of the points
info_prefix = sensor + '/'  # where `create-data --out` wrote the info files, in data_root
class_names = ['Pedestrian', 'Cyclist', 'Car']
metainfo = dict(classes=class_names)
# The region the detectors cover (m, sensor frame): points and boxes outside it are dropped
# below, and the VoD model bases derive their voxel grids and head ranges from it.
point_cloud_range = [0, -25.6, -3, 51.2, 25.6, 2]
# Where the CenterPoint-style heads keep predicted box centres: within 10 m of the range in x
# and y, |z| <= 10 m.
post_center_range = [
    point_cloud_range[0] - 10,
    point_cloud_range[1] - 10,
    -10,
    point_cloud_range[3] + 10,
    point_cloud_range[4] + 10,
    10,
]

# The radar file columns: x, y, z, RCS, v_r, v_r_compensated, time (all 7, as in the VoD
# baseline; the model bases read the count as `num_point_features`).
point_features = ['x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time']
num_point_features = len(point_features)

meta_keys = (
    'sample_idx',
    'frame_id',
    'lidar_path',
    'img_path',  # the frame's image_2 (absent: None): the camera view of the pictures
    'num_pts_feats',
    'point_feature_names',
    'lidar2cam',
    'cam2img',
    'lidar2img',
    'box_mode_3d',
    'box_type_3d',
    'pcd_horizontal_flip',
    'pcd_vertical_flip',
    'pcd_scale_factor',
    'pcd_rotation',
    'pcd_rotation_angle',
    'pcd_trans',
    'transformation_3d_flow',
    'num_fov_dropped_points',
)

# The first transform of both pipelines: another sensor replaces it (and only it).
load_points = dict(
    type='LoadTalk2RadarPoints', use_features=point_features, backend_args=_base_.backend_args
)
# The camera field of view, with each frame's calibration (OpenPCDet's FOV_POINTS_ONLY): VoD
# annotates only what the camera sees. It must come before the augmentations.
fov_filter = dict(type='CameraFOVFilter')
train_pipeline = [
    load_points,
    fov_filter,
    dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
    # OpenPCDet's flip along the x axis (y -> -y) is mmdet3d's horizontal BEV flip.
    dict(type='RandomFlip3D', flip_ratio_bev_horizontal=0.5),
    dict(
        type='GlobalRotScaleTrans',
        rot_range=[0, 0],
        scale_ratio_range=[0.95, 1.05],
        translation_std=[0, 0, 0],
    ),
    dict(type='PointsRangeFilter', point_cloud_range=point_cloud_range),
    dict(type='ObjectRangeFilter', point_cloud_range=point_cloud_range),
    dict(type='PointShuffle'),
    dict(
        type='Pack3DDetInputs', keys=['points', 'gt_bboxes_3d', 'gt_labels_3d'], meta_keys=meta_keys
    ),
]
test_pipeline = [
    load_points,
    fov_filter,
    dict(type='PointsRangeFilter', point_cloud_range=point_cloud_range),
    dict(type='Pack3DDetInputs', keys=['points'], meta_keys=meta_keys),
]
eval_pipeline = test_pipeline

train_dataloader = dict(
    dataset=dict(
        type=dataset_type,
        ann_file=info_prefix + 'vod_infos_train.pkl',
        pipeline=train_pipeline,
        metainfo=metainfo,
    )
)
val_dataloader = dict(
    dataset=dict(
        type=dataset_type,
        ann_file=info_prefix + 'vod_infos_val.pkl',
        pipeline=test_pipeline,
        metainfo=metainfo,
    )
)
# VoD keeps the labels of its test split private: `mim test` evaluates the validation split,
# as the official benchmark figures are reported (the test infos, without labels, serve for
# predictions only).
test_dataloader = val_dataloader

val_evaluator = dict(type='VoDMetric')
test_evaluator = val_evaluator

# Pictures (`common.py`): one PNG per frame.
