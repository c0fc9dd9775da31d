# GGFDetector on Talk2Radar Radar5: a light custom detector (0.32 m pillars, SECOND 32/64/128,
# one GatedGraphFusion per stage, SECONDFPN, CenterPoint head, the packaged MiniLM text
# encoder) on the repository's dataset, schedule and runtime bases, trained for 40 epochs.
# Run from the repository root with the root on PYTHONPATH (the package is imported as
# `projects.GGFDetector.ggf_detector`):
#   PYTHONPATH=$PWD mim train mmdet3d projects/GGFDetector/configs/<this file>
_base_ = [
    '../../../configs/_base_/datasets/talk2radar.py',
    '../../../configs/_base_/schedules/adamw-cosine-80e.py',
    '../../../configs/_base_/default_runtime.py',
]
custom_imports = dict(
    imports=['t2r_plugin', 'projects.GGFDetector.ggf_detector'], allow_failed_imports=False
)

point_cloud_range = _base_.point_cloud_range
voxel_size = [0.32, 0.32, 5]
# Voxel-grid cells along x, y, z.
grid_size = [
    round((point_cloud_range[i + 3] - point_cloud_range[i]) / voxel_size[i]) for i in range(3)
]
model = dict(
    type='GGFDetector',
    data_preprocessor=dict(
        type='Det3DDataPreprocessor',
        voxel=True,
        voxel_layer=dict(
            max_num_points=10,
            point_cloud_range=point_cloud_range,
            voxel_size=voxel_size,
            max_voxels=(16000, 40000),
        ),
    ),
    voxel_encoder=dict(
        type='PillarFeatureNet',
        in_channels=_base_.num_point_features,
        feat_channels=[32],
        with_distance=False,
        voxel_size=voxel_size,
        point_cloud_range=point_cloud_range,
        legacy=False,
        norm_cfg=dict(type='BN1d', eps=1e-3, momentum=0.01),
    ),
    middle_encoder=dict(
        type='PointPillarsScatter', in_channels=32, output_shape=[grid_size[1], grid_size[0]]
    ),
    backbone=dict(
        type='SECOND',
        in_channels=32,
        out_channels=[32, 64, 128],
        layer_nums=[1, 2, 2],
        layer_strides=[2, 2, 2],
    ),
    text_encoder=dict(type='HFTextEncoder', max_length=30),
    ggf_k=2,
    neck=dict(
        type='SECONDFPN',
        in_channels=[32, 64, 128],
        out_channels=[64, 64, 64],
        upsample_strides=[1, 2, 4],
    ),
    bbox_head=dict(
        type='CenterHeadNoVelocity',
        in_channels=192,
        tasks=[dict(num_class=1, class_names=[name]) for name in _base_.class_names],
        common_heads=dict(reg=(2, 2), height=(1, 2), dim=(3, 2), rot=(2, 2)),
        share_conv_channel=32,
        bbox_coder=dict(
            type='CenterPointBBoxCoder',
            pc_range=point_cloud_range[:2],
            post_center_range=_base_.post_center_range,
            max_num=100,
            score_threshold=0.1,
            out_size_factor=2,
            voxel_size=voxel_size[:2],
            code_size=7,
        ),
        separate_head=dict(type='SeparateHead', init_bias=-2.19, final_kernel=3),
        loss_cls=dict(type='mmdet.GaussianFocalLoss', reduction='mean'),
        loss_bbox=dict(type='mmdet.SmoothL1Loss', reduction='mean', loss_weight=0.25),
        norm_bbox=True,
    ),
    train_cfg=dict(
        grid_size=grid_size,
        voxel_size=voxel_size,
        out_size_factor=2,
        dense_reg=1,
        gaussian_overlap=0.1,
        max_objs=100,
        min_radius=2,
        point_cloud_range=point_cloud_range,
        code_weights=[1.0] * 8,
    ),
    test_cfg=dict(
        post_center_limit_range=_base_.post_center_range,
        max_per_img=100,
        max_pool_nms=False,
        min_radius=[0.85, 0.85, 4],
        score_threshold=0.1,
        pc_range=point_cloud_range[:2],
        out_size_factor=2,
        voxel_size=voxel_size[:2],
        nms_type='rotate',
        pre_max_size=1000,
        post_max_size=83,
        nms_thr=0.2,
    ),
)

# The paper's schedule base over 40 epochs (the cosine decays to 1e-6), a checkpoint every 5
# epochs (the last two kept).
max_epochs = 40
param_scheduler = [
    dict(
        type='CosineAnnealingLR',
        T_max=max_epochs,
        eta_min=1e-6,
        begin=0,
        end=max_epochs,
        by_epoch=True,
        convert_to_iter_based=True,
    )
]
train_cfg = dict(max_epochs=max_epochs)
default_hooks = dict(checkpoint=dict(interval=5, max_keep_ckpts=2))

# Trains with the dataset base's extra prompt-aware rotation / scaling after the flip
# (`rot_scale`; the paper's configs flip only).
train_pipeline = _base_.train_pipeline_rot_scale
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
