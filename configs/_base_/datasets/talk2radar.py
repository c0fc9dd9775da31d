# Talk2Radar (prompts on View-of-Delft): the dataset base of every Talk2Radar config.
#
# It reads the 5-scan radar (VoD `radar_5frames`), the paper's Radar5 setting. The sensors
# differ only in `sensor`, `info_prefix` and `point_features`: a config for another sensor sets
# them and re-derives what uses them here (mmengine evaluates a base before the config that
# inherits it, so derived values do not follow a changed variable by themselves), as
# projects/T-RadarNet/configs/*_talk2radar-{radar3,radar1,lidar}.py do.
#
# Data: `t2r create-data --root data/talk2radar --sensor radar_5frames
#        --out data/talk2radar/radar_5frames` (or `t2r synth` first for synthetic data).
#
# The plugin, the runner, the loaders' settings, `data_root` (one key points every config at
# the data: `--cfg-options data_root=DIR`) and the visualizer: `common.py`.
_base_ = ['./common.py']

dataset_type = 'Talk2RadarDataset'
data_root = 'data/talk2radar/'
sensor = 'radar_5frames'  # the VoD folder of the points
info_prefix = sensor + '/'  # where `create-data --out` wrote the info files, in data_root
class_names = ['Pedestrian', 'Cyclist', 'Car']
metainfo = dict(classes=class_names)
# The region the detectors cover (m, sensor frame): points and boxes outside it are dropped
# below, and the Talk2Radar model bases derive their voxel grids and head ranges from it.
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

# The radar file columns are x, y, z, RCS, v_r, v_r_compensated, time; keep any subset that
# starts with x, y, z (the model bases read the count as `num_point_features`).
point_features = ['x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time']
num_point_features = len(point_features)

meta_keys = (
    'sample_idx',
    'frame_id',
    'prompt',
    'prompt_id',
    'prompt_tags',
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
    'prompt_flip_skipped',
    'prompt_frozen_aug',
)

# The first transform of both pipelines: another sensor replaces it (and only it).
load_points = dict(
    type='LoadTalk2RadarPoints', use_features=point_features, backend_args=_base_.backend_args
)
# The paper's augmentation, as the authors train: the horizontal flip only (here prompt-aware).
train_pipeline = [
    load_points,
    dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
    # Swaps left/right words with the flip (skips prompts it cannot rewrite).
    dict(type='PromptAwareRandomFlip3D', flip_ratio_bev_horizontal=0.5),
    dict(type='PointsRangeFilter', point_cloud_range=point_cloud_range),
    dict(type='ObjectRangeFilter', point_cloud_range=point_cloud_range),
    dict(type='PointShuffle'),
    dict(
        type='Pack3DDetInputs', keys=['points', 'gt_bboxes_3d', 'gt_labels_3d'], meta_keys=meta_keys
    ),
]
# An extra augmentation that configs add by name (not the paper's): the prompt-aware global
# rotation (+-45 deg) and scaling (0.95-1.05), right after the flip. It freezes the rotations /
# scalings / translations that the prompt's position, depth or speed words forbid and rewrites
# metre numbers when it scales a depth prompt. A config trains with it by
# `train_dataloader = dict(dataset=dict(pipeline=_base_.train_pipeline_rot_scale))`.
rot_scale = dict(
    type='PromptAwareGlobalRotScaleTrans',
    rot_range=[-0.78539816, 0.78539816],
    scale_ratio_range=[0.95, 1.05],
    translation_std=[0, 0, 0],
)
train_pipeline_rot_scale = [
    step
    for t in train_pipeline
    for step in ([t, rot_scale] if t['type'] == 'PromptAwareRandomFlip3D' else [t])
]
test_pipeline = [
    load_points,
    dict(type='PointsRangeFilter', point_cloud_range=point_cloud_range),
    dict(type='Pack3DDetInputs', keys=['points'], meta_keys=meta_keys),
]
eval_pipeline = test_pipeline

train_dataloader = dict(
    dataset=dict(
        type=dataset_type,
        ann_file=info_prefix + 'talk2radar_infos_train.pkl',
        pipeline=train_pipeline,
        metainfo=metainfo,
    )
)
val_dataloader = dict(
    dataset=dict(
        type=dataset_type,
        ann_file=info_prefix + 'talk2radar_infos_val.pkl',
        pipeline=test_pipeline,
        metainfo=metainfo,
    )
)
# `mim test` evaluates the labelled val split, as the paper does (VoD's test labels are not
# public). Predictions for the test
# split: `test_dataloader.dataset.ann_file=<sensor>/talk2radar_infos_test.pkl` with
# `test_evaluator.format_only=True test_evaluator.submission_dir=DIR` (docs/evaluation.md).
test_dataloader = val_dataloader

val_evaluator = dict(type='Talk2RadarMetric')
test_evaluator = val_evaluator

# Pictures (`common.py`): one PNG per prompt, DIR/<prompt_id>.png.
