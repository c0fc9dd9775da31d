# T-RadarNet on Talk2Radar Radar5 (5-scan 4D radar) with the paper's settings:
# pillars (N = 10, C = 64, 0.16 m, 320 x 320), SECOND 64/128/256, GGF on all stages, Deformable
# FPN (3C), CenterPoint head with DCN separable head, ALBERT base v2 (30 tokens, frozen),
# 80 epochs AdamW 1e-3 / 5e-4 cosine, batch 4 per GPU on 4 GPUs.
#
# The text encoder is named by its Hugging Face hub id: transformers reads it from the local
# Hugging Face cache or downloads it. Without network access, copy the model folder here and
# add `--cfg-options model.text_encoder.model_name_or_path=DIR`, or train the offline variant
# `t-radarnet_pillar016_second_dfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py` (MiniLM).
_base_ = [
    '../../../configs/_base_/models/t-radarnet_pillar016_second_dfpn_ggf_talk2radar.py',
    '../../../configs/_base_/schedules/adamw-cosine-80e.py',
    '../../../configs/_base_/default_runtime.py',
]

model = dict(text_encoder=dict(model_name_or_path='albert/albert-base-v2'))

# Augmentation as the authors train, the dataset base's pipeline: horizontal flip only (here
# prompt-aware: left/right words swap with the flip). The extra prompt-aware rotation / scaling
# (`rot_scale` of the dataset base) is the opt-in variant
# `t-radarnet_pillar016_second_dfpn_ggf_rotscale_4xb4-cosine-80e_...`.

# Evaluation as in the paper: VoD's test labels are not public, so `mim test` evaluates the
# labelled val split as validation does (the evaluator scores the info file of the dataset it
# is given). The `..._talk2radar-radar5-test.py` config writes KITTI predictions of the test
# split for submission instead.
test_dataloader = dict(dataset=dict(ann_file=_base_.info_prefix + 'talk2radar_infos_val.pkl'))
