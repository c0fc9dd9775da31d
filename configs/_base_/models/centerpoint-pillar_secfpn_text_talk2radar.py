# CenterPoint-pillar with SECONDFPN and the plain separable head: T-RadarNet's pillar encoder and
# head geometry with the stock neck/head, conditioned on the prompt: the paper's
# "CenterPoint (Pillar-SFPN)" rows (LiDAR in the paper; radar inputs by default here).
_base_ = ['./t-radarnet.py']

model = dict(
    pts_neck=dict(_delete_=True, type='SECONDFPN', in_channels=[64, 128, 256],
                  out_channels=[128, 128, 128], upsample_strides=[1, 2, 4],
                  norm_cfg=dict(type='BN', eps=1e-3, momentum=0.01),
                  upsample_cfg=dict(type='deconv', bias=False), use_conv_for_no_stride=True),
    pts_bbox_head=dict(
        in_channels=384,
        separate_head=dict(_delete_=True, type='SeparateHead', init_bias=-2.19,
                           final_kernel=3)))
