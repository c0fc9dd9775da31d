# The demo-size T-RadarNet with Place-Gated Fusion (PGF, t2r_plugin/models/text_fusion/place.py)
# instead of the paper's GGF: the same graph features, gated per BEV cell by prompt-predicted
# priors over the cells' positions (x, y, range, azimuth, soft steps) and their features, so
# "on the left", "25 to 40 m away" and "approaching" can act where they mean something; GGF's
# single gate vector per prompt cannot (issue 26, benchmarks/prompt_following.py).
# Training samples prompts as the GGF config does: keeping the prompts of one frame together
# (`sampler=dict(type='FrameGroupedSampler')`) lowered the demo-size mAP from 23.5 to 15.7 EAA
# (benchmarks/README.md, prompt following).
_base_ = ['./t-radarnet_pillar032_second_dfpn_ggf_minilm_1xb4-cosine-400iter_talk2radar-radar5.py']

model = dict(
    fusion=dict(
        stage=dict(
            _delete_=True,
            type='PlaceGatedFusion',
            point_cloud_range=_base_.point_cloud_range,
            num_priors=8,
            content_channels=16,
            k=2,
            graph='max_relative',
            text_pool='max',
        )
    )
)
