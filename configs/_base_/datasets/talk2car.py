# Talk2Car (commands on nuScenes, LiDAR): the dataset base of every Talk2Car config.
#
# One sample per command; its ground truth is the referred object, in the LIDAR_TOP frame
# (x right, y forward, z up). Points: the key frame and 9 earlier sweeps of LIDAR_TOP, with
# x, y, z, intensity and the time lag of the sweep (mmdet3d's nuScenes loading).
#
# Data: `t2r create-data --dataset talk2car --nuscenes-root data/nuscenes
#        --commands data/talk2car/commands --out data/nuscenes` (docs/talk2car.md).
#
# The plugin, the runner, the loaders' settings, `data_root` (one key points every config at
# the data: `--cfg-options data_root=DIR`, the nuScenes root holding the info files) and the
# visualizer: `common.py`.
_base_ = ['./common.py']

dataset_type = 'Talk2CarDataset'
data_root = 'data/nuscenes/'
info_prefix = ''  # where `create-data --out` wrote the info files, in data_root
data_prefix = dict(
    pts='samples/LIDAR_TOP', sweeps='sweeps/LIDAR_TOP', img='', CAM_FRONT='samples/CAM_FRONT'
)
# The 10 nuScenes detection classes; referents of other categories (animals, debris, ...) are
# not trained on but still count in the evaluation.
class_names = [
    'car',
    'truck',
    'construction_vehicle',
    'bus',
    'trailer',
    'barrier',
    'motorcycle',
    'bicycle',
    'pedestrian',
    'traffic_cone',
]
metainfo = dict(classes=class_names)
# The region the detectors cover (m, LiDAR frame): Talk2Car's commands refer to objects the
# front camera sees, so 25.6 m to either side and 76.8 m ahead (y), nuScenes' -5 to 3 m in
# height. Points and boxes outside are dropped in training; referents outside count as misses.
# The model configs derive their voxel grids and head ranges from it.
point_cloud_range = [-25.6, 0.0, -5.0, 25.6, 76.8, 3.0]
post_center_range = [
    point_cloud_range[0] - 10,
    point_cloud_range[1] - 10,
    -10,
    point_cloud_range[3] + 10,
    point_cloud_range[4] + 10,
    10,
]
# 7-d boxes (x, y, z, l, w, h, yaw) as T-RadarNet's head predicts them; True appends the
# referent's (vx, vy) for nuScenes heads with a velocity branch (code_size 9).
with_velocity = False

# x, y, z, intensity, and the time lag (s) of the sweep a point comes from.
num_point_features = 5
sweeps_num = 9

meta_keys = (
    'sample_idx',
    'token',
    'frame_id',
    'prompt',
    'prompt_id',
    'lidar_path',
    'num_pts_feats',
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
    'prompt_frozen_aug',
)

load_points = [
    dict(
        type='LoadPointsFromFile',
        coord_type='LIDAR',
        load_dim=5,
        use_dim=5,
        backend_args=_base_.backend_args,
    ),
    dict(
        type='LoadPointsFromMultiSweeps',
        sweeps_num=sweeps_num,
        use_dim=[0, 1, 2, 3, 4],
        pad_empty_sweeps=True,
        remove_close=True,
        backend_args=_base_.backend_args,
    ),
]
train_pipeline = [
    *load_points,
    dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
    # No flip: in the LiDAR frame of nuScenes a flip of y swaps front and back, one of x swaps
    # left and right, and the commands say "left", "right", "behind", "in front". Rotations and
    # scalings are frozen for commands whose position or distance words they would falsify.
    dict(
        type='PromptAwareGlobalRotScaleTrans',
        rot_range=[-0.3925, 0.3925],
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
    *load_points,
    dict(type='PointsRangeFilter', point_cloud_range=point_cloud_range),
    dict(type='Pack3DDetInputs', keys=['points'], meta_keys=meta_keys),
]
eval_pipeline = test_pipeline

train_dataloader = dict(
    dataset=dict(
        type=dataset_type,
        ann_file=info_prefix + 'talk2car_infos_train.pkl',
        data_prefix=data_prefix,
        pipeline=train_pipeline,
        metainfo=metainfo,
        with_velocity=with_velocity,
    )
)
val_dataloader = dict(
    dataset=dict(
        type=dataset_type,
        ann_file=info_prefix + 'talk2car_infos_val.pkl',
        data_prefix=data_prefix,
        pipeline=test_pipeline,
        metainfo=metainfo,
        with_velocity=with_velocity,
    )
)
# Talk2Car's test commands carry no referred object, so nothing can score them: `mim test`
# evaluates the validation split, as validation does.
test_dataloader = val_dataloader

val_evaluator = dict(type='Talk2CarMetric')
test_evaluator = val_evaluator

# BEV pictures of the commands (`mim test ... --show-dir DIR --task lidar_det`), coloured by
# height, over the region above.
visualizer = dict(point_cloud_range=point_cloud_range, colour_dim=None)
