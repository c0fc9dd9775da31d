# T-RadarNet on Talk2Radar Radar5 with GGF and the Prompt Heatmap Prior in its replay form (not
# the paper's: issue 26): the paper-size counterpart of configs/demo/*_ggf-php-replay_* (the
# motion term through a per-cell network of the motion channels, a replay of past training
# pairs ranking the place and motion terms, every object of each training frame a distractor;
# docs/prompt_following.md, "The replay form, shipped as a config"). Measured at demo size and
# at the grounding benchmark's budget on synthetic data (benchmarks/prompt_following.py,
# variant ggf-php-motion3-ext7-enc-replay-place-all); not trained at this size here.
#
# Needs the VoD labels of the same frames, every object of each frame (the Talk2Radar label_2
# holds a prompt's referents only): `t2r create-data --root data/vod --sensor radar_5frames
# --no-prompts --out data/talk2radar/radar_5frames` writes radar_5frames/vod_infos_train.pkl;
# without it the training stops naming the file.
_base_ = ['./t-radarnet_pillar016_second_dfpn_ggf-php_4xb4-cosine-80e_talk2radar-radar5.py']

model = dict(
    heatmap_prior=dict(
        # head cells of 0.32 m: the demo's means over 3 x 3 cells of 0.64 m (1.9 m) are about 7 x 7
        # here (2.2 m), its extremes over 7 x 7 (4.5 m) about the base's 13 x 13 (4.2 m)
        motion_map=dict(kernel=7, extremes_kernel=13),
        motion_encoder=dict(hidden=32, features=16),
        motion_replay=dict(capacity=4096, batch=64, loss_weight=1.0, place=True),
    ),
)
train_dataloader = dict(dataset=dict(frame_distractors='radar_5frames/vod_infos_train.pkl'))
