# T-RadarNet on Talk2Radar (the architecture: `t-radarnet_second_dfpn_ggf.py`), Radar5 settings:
# pillars 0.16 x 0.16 x 5 m over the dataset's range (320 x 320 pseudo-image, 160 x 160 head
# cells), N = 10 points per pillar, C = 64, the dataset's point features (7 radar features),
# one head task per class.
#
# It inherits the Talk2Radar dataset base beside the architecture: the range, the point
# features and the classes are the dataset's, and every voxel-grid and head setting is derived
# here.
_base_ = ['../datasets/talk2radar.py', './t-radarnet_second_dfpn_ggf.py']

point_cloud_range = _base_.point_cloud_range
voxel_size = [0.16, 0.16, 5]
# Voxel-grid cells along x, y, z.
grid_size = [
    round((point_cloud_range[i + 3] - point_cloud_range[i]) / voxel_size[i]) for i in range(3)
]

model = dict(
    data_preprocessor=dict(
        voxel_layer=dict(point_cloud_range=point_cloud_range, voxel_size=voxel_size)
    ),
    pts_voxel_encoder=dict(
        in_channels=_base_.num_point_features,
        voxel_size=voxel_size,
        point_cloud_range=point_cloud_range,
    ),
    pts_middle_encoder=dict(output_shape=[grid_size[1], grid_size[0]]),
    pts_bbox_head=dict(
        tasks=[dict(num_class=1, class_names=[name]) for name in _base_.class_names],
        bbox_coder=dict(
            pc_range=point_cloud_range[:2],
            post_center_range=_base_.post_center_range,
            voxel_size=voxel_size[:2],
        ),
    ),
    train_cfg=dict(
        pts=dict(grid_size=grid_size, voxel_size=voxel_size, point_cloud_range=point_cloud_range)
    ),
    test_cfg=dict(
        pts=dict(
            post_center_limit_range=_base_.post_center_range,
            pc_range=point_cloud_range[:2],
            voxel_size=voxel_size[:2],
        )
    ),
)
