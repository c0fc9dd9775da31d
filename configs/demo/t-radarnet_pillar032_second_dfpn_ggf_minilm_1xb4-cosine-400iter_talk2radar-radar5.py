# A demo-size T-RadarNet for `t2r demo`: the paper's architecture (pillars -> SECOND, 3 stages ->
# GGF with the prompt on every stage -> Deformable FPN -> CenterPoint head) at a width and grid
# that train in minutes on 2 CPU cores: 0.32 m pillars (160 x 160), channels 32/64/128, a plain
# separable head, the packaged MiniLM text encoder (offline).
# The paper's settings are in projects/T-RadarNet/configs/.
_base_ = [
    '../_base_/models/t-radarnet_pillar016_second_dfpn_ggf_talk2radar.py',
    '../_base_/default_runtime.py',
]

point_cloud_range = _base_.point_cloud_range
voxel_size = [0.32, 0.32, 5]
# Voxel-grid cells along x, y, z.
grid_size = [
    round((point_cloud_range[i + 3] - point_cloud_range[i]) / voxel_size[i]) for i in range(3)
]
channels = [32, 64, 128]
model = dict(
    text_encoder=dict(model_name_or_path=None),  # the packaged MiniLM
    data_preprocessor=dict(voxel_layer=dict(voxel_size=voxel_size, max_voxels=(12000, 12000))),
    pts_voxel_encoder=dict(feat_channels=[channels[0]], voxel_size=voxel_size),
    pts_middle_encoder=dict(in_channels=channels[0], output_shape=[grid_size[1], grid_size[0]]),
    pts_backbone=dict(in_channels=channels[0], out_channels=channels, layer_nums=[1, 2, 2]),
    pts_neck=dict(in_channels=channels, out_channels=[32, 32, 32]),
    pts_bbox_head=dict(
        in_channels=96,
        share_conv_channel=32,
        bbox_coder=dict(voxel_size=voxel_size[:2]),
        separate_head=dict(_delete_=True, type='SeparateHead', init_bias=-2.19, final_kernel=3),
    ),
    train_cfg=dict(pts=dict(grid_size=grid_size, voxel_size=voxel_size)),
    test_cfg=dict(pts=dict(voxel_size=voxel_size[:2])),
)

# With the dataset base's extra prompt-aware rotation / scaling after the flip (`rot_scale`).
train_pipeline = _base_.train_pipeline_rot_scale
train_dataloader = dict(
    batch_size=4, num_workers=0, persistent_workers=False, dataset=dict(pipeline=train_pipeline)
)
val_dataloader = dict(num_workers=0, persistent_workers=False)
test_dataloader = dict(num_workers=0, persistent_workers=False)

# An iteration-based schedule (`t2r demo --iters` overrides max_iters): AdamW as in the paper,
# a short warm-up, then cosine decay.
max_iters = 400
train_cfg = dict(type='IterBasedTrainLoop', max_iters=max_iters, val_interval=max_iters)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')
optim_wrapper = dict(
    type='OptimWrapper',
    optimizer=dict(type='AdamW', lr=2e-3, weight_decay=5e-4),
    clip_grad=dict(max_norm=35, norm_type=2),
)
param_scheduler = [
    dict(type='LinearLR', start_factor=0.1, by_epoch=False, begin=0, end=20),
    dict(
        type='CosineAnnealingLR',
        by_epoch=False,
        begin=20,
        end=max_iters,
        T_max=max_iters - 20,
        eta_min=2e-5,
    ),
]

# The runtime base, logging and checkpointing by iteration.
default_hooks = dict(
    logger=dict(interval=20),
    checkpoint=dict(by_epoch=False, interval=max_iters, max_keep_ckpts=1),
    visualization=dict(vis_task='lidar_det'),
)
log_processor = dict(window_size=20, by_epoch=False)
