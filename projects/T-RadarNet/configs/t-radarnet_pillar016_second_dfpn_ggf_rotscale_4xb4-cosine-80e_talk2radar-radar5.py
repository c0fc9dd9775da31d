# T-RadarNet, Radar5, with the extra prompt-aware global rotation (+-45 deg) and scaling
# (0.95-1.05) of the dataset base (`rot_scale`) after the horizontal flip (opt-in: the paper's
# config, as the authors trained it, flips only). `PromptAwareGlobalRotScaleTrans` freezes the
# rotation / scaling that a prompt's position, depth or speed words forbid and rewrites metre
# numbers when it scales a depth prompt. `benchmarks/grounding.py --augment-effect` measures
# what it changes.
_base_ = ['./t-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py']

train_pipeline = _base_.train_pipeline_rot_scale
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
