# Stock PointPillars made text-conditioned by config (configs/text_conditioned/_base_/: mmdet3d's
# model base, GGF, the packaged MiniLM) on Talk2Radar Radar5, with the paper's schedule. Trains
# as shipped on data/talk2radar (`--cfg-options data_root=DIR` for data elsewhere).
_base_ = [
    '../_base_/models/pointpillars_hv_secfpn_ggf_talk2radar.py',
    '../_base_/schedules/adamw-cosine-80e.py',
    '../_base_/default_runtime.py',
]

# Trains with the dataset base's extra prompt-aware rotation / scaling after the flip
# (`rot_scale`; the paper's configs flip only).
train_pipeline = _base_.train_pipeline_rot_scale
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
