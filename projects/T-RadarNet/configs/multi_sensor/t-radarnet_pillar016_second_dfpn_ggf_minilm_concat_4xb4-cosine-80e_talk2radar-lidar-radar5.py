# T-RadarNet on LiDAR + Radar5 with concat + conv sensor fusion, offline (packaged MiniLM-L6).
_base_ = [
    './t-radarnet_pillar016_second_dfpn_ggf_concat_4xb4-cosine-80e_talk2radar-lidar-radar5.py'
]

model = dict(text_encoder=dict(model_name_or_path=None))  # None: the packaged MiniLM
