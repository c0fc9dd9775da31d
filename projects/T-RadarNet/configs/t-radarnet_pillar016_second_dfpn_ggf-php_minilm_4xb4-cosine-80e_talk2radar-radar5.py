# T-RadarNet + Prompt Heatmap Prior (the config without _minilm_) with the offline MiniLM text
# encoder instead of ALBERT, as every _minilm_ config.
_base_ = ['./t-radarnet_pillar016_second_dfpn_ggf-php_4xb4-cosine-80e_talk2radar-radar5.py']

model = dict(text_encoder=dict(model_name_or_path=None))  # None: the packaged MiniLM
