# T-RadarNet on LiDAR + Radar5 with text-routed sensor fusion, offline: the packaged MiniLM-L6
# text encoder instead of ALBERT base v2.
_base_ = [
    './t-radarnet_pillar016_second_dfpn_ggf_text-routed_4xb4-cosine-80e_talk2radar-lidar-radar5.py'
]

model = dict(text_encoder=dict(model_name_or_path=None))  # None: the packaged MiniLM
