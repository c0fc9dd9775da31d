# T-RadarNet, Radar5, with the GGF text vector of the authors' public code instead of the
# paper's eq. (5): ALBERT's `pooler_output` (the [CLS] token through ALBERT's dense + tanh
# pooler) gates every stage, not the max over the valid tokens. `text_pool='pooled'` reads the
# text encoder's sentence vector, which is the mean over the valid tokens unless the encoder's
# `pooling` is 'pooler', so both are set.
_base_ = ['./t-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py']

model = dict(
    text_encoder=dict(pooling='pooler'),
    fusion=dict(stage=dict(text_pool='pooled')),
)
