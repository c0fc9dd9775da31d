# CenterFormer (Zhou et al. 2022, mmdet3d's projects/CenterFormer) conditioned on the prompt,
# on Talk2Radar Radar5: the Talk2Radar paper's CenterFormer benchmark rows, here with GGF (the
# HDP and MHCA rows inherit this config and change the fusion).
#
# Needs mmdet3d's CenterFormer project, which ships only in mmdet3d's source repository (not in
# its wheel), and this repository's root on PYTHONPATH (projects/ is a namespace package
# shared by both checkouts):
#   PYTHONPATH=$PWD:/path/to/mmdetection3d mim train mmdet3d THIS_CONFIG
# (mmdetection3d at v1.4.0; einops, which it imports, is in requirements/stack.txt).
# `projects.TextCenterFormer.text_centerformer` gives its CUDA-only operations CPU
# implementations; CUDA tensors keep mmcv's kernels (projects/TextCenterFormer/README.md).
#
# Where the prompt is fused: CenterFormer's backbone (`DeformableDecoderRPN`) is backbone,
# neck, heatmap head and transformer in one module and returns the transformer's centre
# queries, not BEV stages, so the backbone-output fusion of the other detectors does not fit.
# The fusion conditions the BEV map the backbone receives instead (`fuse_at='backbone_input'`:
# the sparse encoder's 256-channel map, 64 x 64 cells of 0.8 m here): every stage, the heatmap
# and the centre queries picked from it then depend on the prompt.
#
# Settings: the paper's Talk2Radar data and schedule (AdamW 1e-3, weight decay 5e-4, cosine,
# 80 epochs, batch 4 per GPU on 4 GPUs, ALBERT base v2, 30 tokens, frozen, horizontal flip
# only); CenterFormer's Waymo model (0.1 m voxels averaged by dynamic voxelization, sparse
# encoder, SECOND-attention RPN, 2-layer deformable decoder, IoU and corner losses, multi-class
# 3D NMS) over the dataset's range, with plain BN instead of SyncBN and one task for
# Pedestrian / Cyclist / Car.
_base_ = [
    '../../../configs/_base_/datasets/talk2radar.py',
    '../../../configs/_base_/schedules/adamw-cosine-80e.py',
    '../../../configs/_base_/default_runtime.py',
]
custom_imports = dict(
    imports=[
        'projects.CenterFormer.centerformer',
        't2r_plugin',
        'projects.TextCenterFormer.text_centerformer',
    ],
    allow_failed_imports=False,
)

point_cloud_range = _base_.point_cloud_range
voxel_size = [0.1, 0.1, 0.125]
# Voxel-grid cells along x, y, z (512 x 512 x 40).
grid_size = [
    round((point_cloud_range[i + 3] - point_cloud_range[i]) / voxel_size[i]) for i in range(3)
]
tasks = [dict(num_class=3, class_names=list(_base_.class_names))]
# mmdet3d's config uses SyncBN throughout; plain BN here (2-D in the backbone, 1-D in the head,
# whose layers are Conv1d over the queries), as the other Talk2Radar configs train.
norm_cfg = dict(type='BN', eps=1e-3, momentum=0.01)

model = dict(
    type='TextConditioned3DDetector',
    detector_type='CenterFormer',
    fuse_at='backbone_input',
    text_encoder=dict(
        type='HFTextEncoder', model_name_or_path='albert/albert-base-v2', max_length=30, frozen=True
    ),
    fusion=dict(
        type='MultiStageFusion',
        in_channels=[256],
        stage=dict(type='GatedGraphFusion', k=2, graph='max_relative', text_pool='max'),
    ),
    data_preprocessor=dict(
        type='Det3DDataPreprocessor',
        voxel=True,
        voxel_type='dynamic',
        voxel_layer=dict(
            max_num_points=-1,
            point_cloud_range=point_cloud_range,
            voxel_size=voxel_size,
            max_voxels=(-1, -1),
        ),
    ),
    voxel_encoder=dict(
        type='DynamicSimpleVFE', point_cloud_range=point_cloud_range, voxel_size=voxel_size
    ),
    middle_encoder=dict(
        type='SparseEncoder',
        in_channels=_base_.num_point_features,
        sparse_shape=[grid_size[2] + 1, grid_size[1], grid_size[0]],
        order=('conv', 'norm', 'act'),
        norm_cfg=dict(type='BN1d', eps=1e-3, momentum=0.01),
        encoder_channels=((16, 16, 32), (32, 32, 64), (64, 64, 128), (128, 128)),
        encoder_paddings=((1, 1, 1), (1, 1, 1), (1, 1, [0, 1, 1]), (1, 1)),
        block_type='basicblock',
    ),
    backbone=dict(
        type='DeformableDecoderRPN',
        layer_nums=[5, 5, 1],
        ds_num_filters=[256, 256, 128],
        num_input_features=256,
        tasks=tasks,
        classes=len(_base_.class_names),
        use_gt_training=True,
        corner=True,
        assign_label_window_size=1,
        obj_num=500,
        norm_cfg=norm_cfg,
        transformer_config=dict(
            depth=2,
            n_heads=6,
            dim_single_head=64,
            dim_ffn=256,
            dropout=0.3,
            out_attn=False,
            n_points=15,
        ),
    ),
    bbox_head=dict(
        type='CenterFormerBboxHead',
        in_channels=256,
        tasks=tasks,
        weight=2,
        corner_loss=True,
        iou_loss=True,
        assign_label_window_size=1,
        norm_cfg=dict(type='BN1d', eps=1e-3, momentum=0.01),
        code_weights=[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
        common_heads={'reg': (2, 2), 'height': (1, 2), 'dim': (3, 2), 'rot': (2, 2), 'iou': (1, 2)},
    ),
    train_cfg=dict(
        grid_size=grid_size,
        voxel_size=voxel_size,
        out_size_factor=4,
        dense_reg=1,
        gaussian_overlap=0.1,
        point_cloud_range=point_cloud_range,
        max_objs=500,
        min_radius=2,
        code_weights=[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
    ),
    test_cfg=dict(
        post_center_limit_range=_base_.post_center_range,
        nms=dict(
            use_rotate_nms=False,
            use_multi_class_nms=True,
            # per class, in the order of class_names: Pedestrian, Cyclist, Car
            nms_pre_max_size=[1000, 1000, 1000],
            nms_post_max_size=[100, 100, 100],
            nms_iou_threshold=[0.55, 0.55, 0.8],
        ),
        score_threshold=0.1,
        pc_range=point_cloud_range[:2],
        out_size_factor=4,
        voxel_size=voxel_size[:2],
        obj_num=500,
    ),
)

# Augmentation and evaluation as in the paper's T-RadarNet Radar5 config: horizontal flip only
# (prompt-aware), `mim test` on the labelled val split.
test_dataloader = dict(dataset=dict(ann_file=_base_.info_prefix + 'talk2radar_infos_val.pkl'))
