"""Variants of benchmarks/prompt_following.py whose training data differ from the demo's: with
``all_distractors`` every object of a frame that a prompt leaves out is a distractor (the
synthetic set's own ``label_2`` holds only the first prompt's referents)."""

import os

import pytest
from mmdet3d.registry import DATASETS
from mmengine.registry import init_default_scope

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.datasets.distractors import _object_key
from t2r_plugin.datasets.synthetic.object_infos import OBJECT_INFOS
from t2r_plugin.io.safe_load import load_info_file
from tests import REPO
from tests.configs._benchmarks import load_benchmark


@pytest.fixture(scope='module')
def bench():
    return load_benchmark('prompt_following')


def _train_set(bench, variant, root):
    cfg = bench.variant_config(variant, root, str(REPO / 'unused'), 4, 3, None)
    ds_cfg = cfg.train_dataloader.dataset
    ds_cfg.data_root = root
    init_default_scope('mmdet3d')
    return DATASETS.build(ds_cfg)


def test_every_object_variants_train_against_every_object_the_prompt_leaves_out(bench, tmp_path):
    root = str(tmp_path / 'data')
    bench.make_synthetic_set(root, 12, seed=3, prompt_sampling='contrastive')
    cfg = bench.variant_config(
        'ggf-php-motion3-ext7-rank-all', root, str(tmp_path / 'w'), 4, 3, None
    )
    path = str(tmp_path / 'data' / OBJECT_INFOS)
    assert cfg.train_dataloader.dataset.frame_distractors == OBJECT_INFOS
    mtime = os.stat(path).st_mtime_ns  # variant_config wrote it, object_infos not again
    assert bench.object_infos(cfg, root, 3) == path and os.stat(path).st_mtime_ns == mtime
    frames = {f['frame_id']: f['instances'] for f in load_info_file(path)['data_list']}
    plain = _train_set(bench, 'ggf-php-motion3-ext7-rank', root)
    every = _train_set(bench, 'ggf-php-motion3-ext7-rank-all', root)
    count = lambda ds: sum(len(ds.get_data_info(i)['distractors']) for i in range(len(ds)))  # noqa: E731
    assert count(every) > count(plain)
    for i in range(len(every)):
        info = every.get_data_info(i)
        own = {_object_key(r) for r in info['instances']}
        assert not own & {_object_key(d) for d in info['distractors']}
        assert len(info['instances']) + len(info['distractors']) == len(frames[info['frame_id']])


@pytest.mark.parametrize(
    'variant, scale', [('ggf-php-motion3-ext7-disc', 1.0), ('ggf-php-motion3-ext7-disc8', 8.0)]
)
def test_discriminant_variants_build_a_prior_whose_coefficient_starts_at_their_scale(
    bench, variant, scale
):
    from mmdet3d.registry import MODELS

    cfg = bench.variant_config(variant, str(REPO / 'unused'), str(REPO / 'unused'), 4, 0, None)
    # what the detector fills in from its head; any text width (the constant is under test)
    prior_cfg = dict(
        cfg.model.heatmap_prior,
        num_classes=3,
        in_channels=cfg.model.pts_bbox_head.in_channels,
        text_channels=32,
    )
    init_default_scope('mmdet3d')
    prior = MODELS.build(prior_cfg)
    prior.init_weights()
    assert prior.motion_discriminant is not None
    assert not prior.w_discriminant.weight.any() and (prior.w_discriminant.bias == scale).all()


@pytest.mark.parametrize(
    'variant, channels, encoded, rank',
    [
        ('ggf-php-motion3-ext7-enc', 11, 16, 0.0),
        ('ggf-php-motion3-ext7-prof', 13, 0, 0.0),
        ('ggf-php-motion3-ext7-prof-enc', 13, 16, 0.0),
        ('ggf-php-motion3-ext7-enc-replay', 11, 16, 0.0),
        ('ggf-php-motion3-ext7-rank-enc-replay', 11, 16, 1.0),
        ('ggf-php-motion3-ext7-enc-replay-place', 11, 16, 0.0),
    ],
)
def test_encoder_profile_and_replay_variants_build_the_prior_they_name(
    bench, variant, channels, encoded, rank
):
    from mmdet3d.registry import MODELS

    cfg = bench.variant_config(variant, str(REPO / 'unused'), str(REPO / 'unused'), 4, 0, None)
    motion_map = cfg.model.heatmap_prior.motion_map
    # the 3 x 3 / 7 x 7 form's windows kept, the shipped config's columns and units kept
    assert (motion_map.kernel, motion_map.extremes_kernel) == (3, 7)
    assert motion_map.velocity_scale == 1.0 and motion_map.time_column == 6
    init_default_scope('mmdet3d')
    prior = MODELS.build(
        dict(
            cfg.model.heatmap_prior,
            num_classes=3,
            in_channels=cfg.model.pts_bbox_head.in_channels,
            text_channels=32,
        )
    )
    assert prior.num_motion == channels and prior.num_motion_read == channels + encoded
    assert (prior.motion_encoder is not None) == bool(encoded)
    assert prior.rank_loss_weight == rank
    replays = 'replay' in variant
    assert (prior.motion_replay is not None) == replays
    if replays:
        assert (prior.motion_replay.capacity, prior.replay_batch) == (4096, 64)
        assert prior.replay_place == ('place' in variant)
    if replays:  # the replays measured with and without -all
        # -all: the same prior, every object the prompt leaves out a distractor (the
        # every-object infos are built from a set: the first test above)
        every = bench.VARIANTS[f'{variant}-all']
        assert every == dict(bench.VARIANTS[variant], all_distractors=True)


def test_the_shipped_replay_config_is_the_variant_measured_at_both_budgets(bench, tmp_path):
    root = str(tmp_path / 'data')
    bench.make_synthetic_set(root, 12, seed=3, prompt_sampling='contrastive')
    shipped, measured = (
        bench.variant_config(name, root, str(tmp_path / 'w'), 4, 3, None)
        for name in ('ggf-php-replay', 'ggf-php-motion3-ext7-enc-replay-place-all')
    )
    for key in ('model', 'train_dataloader', 'optim_wrapper', 'param_scheduler', 'train_cfg'):
        assert shipped[key] == measured[key], key
    assert shipped.train_dataloader.dataset.frame_distractors == OBJECT_INFOS
    # the shipped config with its replay's loss at weight 2
    heavier = bench.variant_config(
        'ggf-php-motion3-ext7-enc-replay2-place-all', root, str(tmp_path / 'w'), 4, 3, None
    )
    assert heavier.model.heatmap_prior.motion_replay.loss_weight == 2.0
    heavier.model.heatmap_prior.motion_replay.loss_weight = 1.0
    assert heavier.model == shipped.model and heavier.train_dataloader == shipped.train_dataloader
    # the shipped config relative to the best of the head's candidates
    candidates = bench.variant_config(
        'ggf-php-replay-candidates', root, str(tmp_path / 'c'), 4, 3, None
    )
    assert candidates.model.heatmap_prior.pop('candidate_score') == 0.2
    assert candidates.model == shipped.model
    assert candidates.train_dataloader == shipped.train_dataloader
