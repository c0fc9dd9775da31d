# The GGF + Prompt Heatmap Prior demo (configs/demo/*_ggf-php_*) with what taught it motion and
# place best (issue 26, docs/prompt_following.md): the motion map's means over 3 x 3 head cells
# and its extremes over 7 x 7, the motion term reading a per-cell network of those channels
# (crossing lies between standing and radial motion on each Doppler channel, a band no linear
# read-out selects), a replay of 64 past training pairs a step ranking the place and motion
# terms (`motion_replay`; more than half of the prompts name neither a motion nor a speed) and
# every object of the frame the prompt leaves out as a distractor, from the VoD info file of the
# same frames (`t2r demo` writes it for its synthetic set; t2r_plugin/datasets/synthetic/
# object_infos.py; on the release: `t2r create-data --no-prompts` of VoD into radar_5frames/).
# Benchmark variant `ggf-php-motion3-ext7-enc-replay-place-all` (benchmarks/prompt_following.py).
_base_ = [
    './t-radarnet_pillar032_second_dfpn_ggf-php_minilm_1xb4-cosine-400iter_talk2radar-radar5.py'
]

model = dict(
    heatmap_prior=dict(
        motion_map=dict(kernel=3, extremes_kernel=7),
        motion_encoder=dict(hidden=32, features=16),
        # the pairs keep their motion channels and position encoding, fixed inputs, so they stay
        # valid while the prior learns
        motion_replay=dict(capacity=4096, batch=64, loss_weight=1.0, place=True),
    ),
)
# every object of each training frame (relative to data_root); the frame's other prompts'
# referents too
train_dataloader = dict(dataset=dict(frame_distractors='radar_5frames/vod_infos_train.pkl'))
