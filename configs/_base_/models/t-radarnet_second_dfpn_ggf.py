# T-RadarNet (Talk2Radar paper, "Methods"), what does not depend on the dataset: pillar encoder
# (C = 64) -> SECOND backbone (3 stages) -> Gated Graph Fusion with the prompt on every stage ->
# Deformable FPN -> CenterPoint head with a deformable-conv separable head; loss = Gaussian
# focal heatmap + 0.25 * smooth-L1. N = 10 points per pillar (the radar setting).
#
# The T-RadarNet model bases of the datasets (`t-radarnet_pillar016_second_dfpn_ggf_{talk2radar,
# talk2car}.py`) inherit this file beside their dataset base and derive the rest from the
# dataset (mmengine shares values between configs only along their chain of bases, never
# between two bases of one config): the pillar size, grid and range of every part, the point
# features, the head's tasks.
model = dict(
    type='TextConditioned3DDetector',
    detector_type='CenterPoint',
    # The paper uses ALBERT (30 tokens); the offline default is the packaged MiniLM. Point
    # `model_name_or_path` at a local albert-base-v2 folder to follow the paper exactly.
    text_encoder=dict(type='HFTextEncoder', model_name_or_path=None, max_length=30, frozen=True),
    # GGF on all three backbone stages (k = 2 shift neighbourhood, tokens max-pooled).
    fusion=dict(
        type='MultiStageFusion',
        stage=dict(type='GatedGraphFusion', k=2, graph='max_relative', text_pool='max'),
    ),
    data_preprocessor=dict(
        type='Det3DDataPreprocessor',
        voxel=True,
        voxel_layer=dict(max_num_points=10, max_voxels=(16000, 40000)),
    ),
    pts_voxel_encoder=dict(
        type='PillarFeatureNet',
        feat_channels=[64],
        with_distance=False,
        norm_cfg=dict(type='BN1d', eps=1e-3, momentum=0.01),
        legacy=False,
    ),
    pts_middle_encoder=dict(type='PointPillarsScatter', in_channels=64),
    pts_backbone=dict(
        type='SECOND',
        in_channels=64,
        out_channels=[64, 128, 256],  # C, 2C, 4C at strides 2, 4, 8
        layer_nums=[3, 5, 5],
        layer_strides=[2, 2, 2],
        norm_cfg=dict(type='BN', eps=1e-3, momentum=0.01),
        conv_cfg=dict(type='Conv2d', bias=False),
    ),
    # Deformable FPN: DCNv3 per stage, transposed convs to stage 1, concat -> 3C = 192.
    pts_neck=dict(
        type='DeformableFPN',
        in_channels=[64, 128, 256],
        out_channels=[64, 64, 64],
        upsample_strides=[1, 2, 4],
    ),
    pts_bbox_head=dict(
        type='CenterHeadNoVelocity',  # 7-d boxes: VoD boxes have no velocity
        in_channels=192,
        common_heads=dict(reg=(2, 2), height=(1, 2), dim=(3, 2), rot=(2, 2)),
        share_conv_channel=64,
        bbox_coder=dict(
            type='CenterPointBBoxCoder',
            max_num=100,
            score_threshold=0.1,
            out_size_factor=2,  # head cells: every 2nd pillar
            code_size=7,
        ),
        separate_head=dict(
            type='DCNSeparateHead',
            # mmcv's DCN (its parameters and state dict), computed by mmcv's kernel on CUDA and
            # by PyTorch sampling on the CPU, where mmcv's kernel is ~7x slower.
            dcn_config=dict(
                type='DCNAuto', in_channels=64, out_channels=64, kernel_size=3, padding=1, groups=4
            ),
            init_bias=-2.19,
            final_kernel=3,
        ),
        loss_cls=dict(type='mmdet.GaussianFocalLoss', reduction='mean'),
        loss_bbox=dict(type='mmdet.SmoothL1Loss', reduction='mean', loss_weight=0.25),
        norm_bbox=True,
    ),
    train_cfg=dict(
        pts=dict(
            out_size_factor=2,
            dense_reg=1,
            gaussian_overlap=0.1,
            max_objs=100,
            min_radius=2,
            code_weights=[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
        )
    ),
    test_cfg=dict(
        pts=dict(
            max_per_img=100,
            max_pool_nms=False,
            min_radius=[0.85, 0.85, 4],
            score_threshold=0.1,
            out_size_factor=2,
            nms_type='rotate',
            pre_max_size=1000,
            post_max_size=83,
            nms_thr=0.2,
        )
    ),
)
