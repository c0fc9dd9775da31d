# T-RadarNet on Talk2Car (nuScenes LiDAR): the architecture of the Talk2Radar model
# (`t-radarnet_second_dfpn_ggf.py`) with the paper's LiDAR settings (N = 32 points per pillar,
# C = 64, 0.16 m pillars) on the Talk2Car region and features: pillar encoder (5 features: x,
# y, z, intensity, sweep time lag) -> SECOND 64/128/256 -> GGF with the command on every stage
# -> Deformable FPN (3C = 192) -> CenterPoint head with a deformable-conv separable head, the
# nuScenes class groups as tasks, 7-d boxes.
#
# It inherits the Talk2Car dataset base beside the architecture, whose range (51.2 x 76.8 m
# ahead of the car) gives a 320 x 480 pseudo-image, 160 x 240 head cells.
_base_ = ['../datasets/talk2car.py', './t-radarnet_second_dfpn_ggf.py']

point_cloud_range = _base_.point_cloud_range
voxel_size = [0.16, 0.16, point_cloud_range[5] - point_cloud_range[2]]
# Voxel-grid cells along x, y, z.
grid_size = [
    round((point_cloud_range[i + 3] - point_cloud_range[i]) / voxel_size[i]) for i in range(3)
]
# mmdet3d's grouping of the nuScenes classes into CenterPoint tasks.
tasks = [
    dict(num_class=1, class_names=['car']),
    dict(num_class=2, class_names=['truck', 'construction_vehicle']),
    dict(num_class=2, class_names=['bus', 'trailer']),
    dict(num_class=1, class_names=['barrier']),
    dict(num_class=2, class_names=['motorcycle', 'bicycle']),
    dict(num_class=2, class_names=['pedestrian', 'traffic_cone']),
]

model = dict(
    # ALBERT base v2, 30 tokens, frozen (paper). Offline: point model_name_or_path at a local
    # copy of the model folder.
    text_encoder=dict(model_name_or_path='albert/albert-base-v2'),
    data_preprocessor=dict(
        voxel_layer=dict(
            max_num_points=32,
            point_cloud_range=point_cloud_range,
            voxel_size=voxel_size,
            max_voxels=(40000, 60000),
        )
    ),
    pts_voxel_encoder=dict(
        in_channels=_base_.num_point_features,
        voxel_size=voxel_size,
        point_cloud_range=point_cloud_range,
    ),
    pts_middle_encoder=dict(output_shape=[grid_size[1], grid_size[0]]),
    pts_bbox_head=dict(
        tasks=tasks,
        bbox_coder=dict(
            pc_range=point_cloud_range[:2],
            post_center_range=_base_.post_center_range,
            max_num=200,
            voxel_size=voxel_size[:2],
        ),
    ),
    train_cfg=dict(
        pts=dict(grid_size=grid_size, voxel_size=voxel_size, point_cloud_range=point_cloud_range)
    ),
    test_cfg=dict(
        pts=dict(
            post_center_limit_range=_base_.post_center_range,
            min_radius=[4, 12, 10, 1, 0.85, 0.175],
            pc_range=point_cloud_range[:2],
            voxel_size=voxel_size[:2],
        )
    ),
)
