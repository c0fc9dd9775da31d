# The demo-size T-RadarNet with the paper's GGF plus a Prompt Heatmap Prior (PHP,
# t2r_plugin/models/text_fusion/heatmap_prior.py): a prompt-predicted bias on the CenterPoint
# heatmap logits, linear in every BEV cell's position (x, y, range, azimuth, soft steps) and in
# a projection of its features, in soft steps at the lengths and speeds the prompt names
# ("between 5 and 15 m", "faster than 3 m/s") and in the radar's per-cell Doppler and trail
# velocity, so "on the left", "closer than 15 m" and "approaching" raise the heatmap where they
# hold and lower it elsewhere; GGF's one gate vector per prompt cannot (issue 26,
# benchmarks/prompt_following.py). GGF is kept as the paper has it.
_base_ = ['./t-radarnet_pillar032_second_dfpn_ggf_minilm_1xb4-cosine-400iter_talk2radar-radar5.py']

model = dict(
    heatmap_prior=dict(
        type='PromptHeatmapPrior',
        point_cloud_range=_base_.point_cloud_range,
        token_channels=64,
        content_channels=16,
        x_step=2.5,
        y_step=1.5,
        word_buckets=4096,
        quantity_buckets=1024,
        # radar columns x, y, z, RCS, v_r, v_r_compensated, time (scans)
        # velocities in m/s (a walker's 1.4 m/s is 1.4, not 0.28): the motion coefficients need
        # not grow past what 400 Adam steps reach
        # over 7 x 7 head cells with the window's largest per-cell Doppler either way: a
        # moving-away object's returns lie on its rear face and earlier positions, nearer than
        # its centre (its 3 x 3 window held radar points in 66 % of synthetic frames, 7 x 7 in
        # 99 %), and the extremes are not diluted by the road returns a wide window takes in
        motion_map=dict(
            velocity_column=5,
            time_column=6,
            scan_period=0.077,
            kernel=7,
            velocity_scale=1.0,
            extremes=True,
        ),
        # "on the left" means the same for every class: one set of place / motion / quantity
        # coefficients for all (the content and constant terms stay per class)
        shared_coefficients=True,
        # lower the answer where the prompt does not hold, relative to where it holds best;
        # never raise the background: the additive bias made the demo's losses spike
        # (benchmarks/README.md, prompt following)
        suppress='below-best',
        loss_weight=0.0,
        # the head's heatmap loss on its heatmap before the prior too: the head stays a detector
        # of the referents on its own (trained through the sum only, it left the class to the
        # prior, and a prompt's further referents lost AP)
        base_loss_weight=1.0,
    ),
    # referents against the objects of the same frame the prompt leaves out (the frame's other
    # prompts' referents): the focal loss hardly penalises answering them (datasets/distractors.py)
    referent_loss=dict(loss_weight=1.0),
)
train_dataloader = dict(dataset=dict(frame_distractors=True))
# the prior's word rows learn only from the prompts holding their word: 5x the detector's rate
optim_wrapper = dict(paramwise_cfg=dict(custom_keys={'heatmap_prior': dict(lr_mult=5.0)}))
