# T-RadarNet on Talk2Radar Radar5 with Place-Gated Fusion (PGF) instead of GGF (not the paper's:
# issue 26): GGF's graph features gated per BEV cell by prompt-predicted priors over the cells'
# positions and features, so left/right, depth and motion words can act where they mean
# something (t2r_plugin/models/text_fusion/place.py). The offline MiniLM encoder as in the _minilm_
# config; measured at demo size only, in benchmarks/prompt_following.py (configs/demo/*_pgf_*).
_base_ = ['./t-radarnet_pillar016_second_dfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py']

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
