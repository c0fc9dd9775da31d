# T-RadarNet on Talk2Radar Radar5 with the paper's GGF plus a Prompt Heatmap Prior (PHP, not the
# paper's: issue 26): a prompt-predicted bias on the CenterPoint heatmap logits, linear in every
# BEV cell's position (x, y, range, azimuth, soft steps), in a projection of its features, in soft
# steps at the lengths and speeds the prompt names and in the radar's per-cell Doppler and trail
# velocity, so left/right, depth and motion words lower the heatmap where they do not hold
# (t2r_plugin/models/text_fusion/heatmap_prior.py), trained with the referent loss against the
# objects of the frame the prompt leaves out (t2r_plugin/datasets/distractors.py). Measured at
# demo size in benchmarks/prompt_following.py (configs/demo/*_ggf-php_*); not trained at this
# size here.
_base_ = ['./t-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py']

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
        # radar columns x, y, z, RCS, v_r, v_r_compensated, time (scans; VoD's radar ~13 Hz)
        # over 13 x 13 head cells of 0.32 m (4.2 m, about the demo config's 7 x 7 cells of
        # 0.64 m) with the window's largest per-cell Doppler either way: a moving-away object's
        # returns lie on its rear face and earlier positions, nearer than its centre, and the
        # extremes are not diluted by the road returns a wide window takes in (measured on the
        # demo-size detector only: configs/demo/*_ggf-php_*, benchmarks/prompt_following.py)
        motion_map=dict(
            velocity_column=5,
            time_column=6,
            scan_period=0.077,
            kernel=13,
            velocity_scale=1.0,
            extremes=True,
        ),
        # "on the left" means the same for every class: one set of place / motion / quantity
        # coefficients for all (the content and constant terms stay per class)
        shared_coefficients=True,
        # lower the answer where the prompt does not hold, relative to where it holds best;
        # never raise the background
        suppress='below-best',
        loss_weight=0.0,
        # the head's heatmap loss on its heatmap before the prior too: the head stays a detector
        # of the referents on its own (trained through the sum only, it left the class to the
        # prior, and a prompt's further referents lost AP)
        base_loss_weight=1.0,
    ),
    referent_loss=dict(loss_weight=1.0),
)
# The distractors: the referents of the frame's other prompts. The release has one prompt per
# frame, so add every object of each frame from VoD's own labels:
# `--cfg-options train_dataloader.dataset.frame_distractors=radar_5frames/vod_infos_train.pkl`
# (`t2r create-data --no-prompts` on the VoD release).
train_dataloader = dict(dataset=dict(frame_distractors=True))
# the prior's word rows learn only from the prompts holding their word: 5x the detector's rate
optim_wrapper = dict(paramwise_cfg=dict(custom_keys={'heatmap_prior': dict(lr_mult=5.0)}))
