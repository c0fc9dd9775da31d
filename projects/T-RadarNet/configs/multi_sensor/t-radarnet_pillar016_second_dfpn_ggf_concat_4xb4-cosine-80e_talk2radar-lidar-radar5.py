# T-RadarNet on LiDAR + Radar5 with concat + conv sensor fusion (as mmdet3d BEVFusion's
# ConvFuser): the text-routed config with a fusion that does not read the prompt.
_base_ = [
    './t-radarnet_pillar016_second_dfpn_ggf_text-routed_4xb4-cosine-80e_talk2radar-lidar-radar5.py'
]

model = dict(sensor_fusion=dict(type='ConcatConvSensorFusion'))
