"""The GGF + Prompt Heatmap Prior demo configs: the GGF demo with ``heatmap_prior`` on the head,
and its replay form (motion encoder, the replay of place and motion, every object of the frame
a distractor); each trains a couple of iterations on a contrastive synthetic set, the
counterfactual evaluation runs on its checkpoint, and its text-blind twin drops the prior with
the text."""

import os.path as osp

import pytest
from mmengine.config import Config

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.cli import build_parser
from t2r_plugin.config_files import (
    DEMO_CONFIG,
    PHP_DEMO_CONFIG,
    PHP_REPLAY_DEMO_CONFIG,
    config_file,
)
from t2r_plugin.datasets.synthetic.object_infos import OBJECT_INFOS
from t2r_plugin.demo import FUSION_CONFIGS, demo_config, text_blind, write_distractor_infos
from t2r_plugin.engine.runner import Talk2RadarRunner
from t2r_plugin.evaluation.functional.prompt_following import ATTRIBUTES, evaluate_prompt_following
from t2r_plugin.models.text_fusion import PromptHeatmapPrior
from t2r_plugin.testing import short_run, single_thread, write_synthetic_set


def test_the_config_is_the_ggf_demo_plus_the_heatmap_prior_and_the_referent_loss():
    cfg = Config.fromfile(str(config_file(PHP_DEMO_CONFIG)))
    prior = cfg.model.heatmap_prior
    assert prior.type == 'PromptHeatmapPrior'
    assert prior.point_cloud_range == cfg.point_cloud_range
    assert prior.suppress == 'below-best' and prior.loss_weight == 0
    assert prior.base_loss_weight == 1.0  # the head keeps its own loss before the prior
    assert prior.motion_map.kernel == 7 and prior.motion_map.extremes is True
    assert cfg.model.referent_loss == dict(loss_weight=1.0)
    assert cfg.train_dataloader.dataset.frame_distractors is True
    assert cfg.optim_wrapper.paramwise_cfg.custom_keys == {'heatmap_prior': dict(lr_mult=5.0)}
    ggf = Config.fromfile(str(config_file(DEMO_CONFIG)))
    del cfg.model['heatmap_prior'], cfg.model['referent_loss']
    del cfg.train_dataloader.dataset['frame_distractors'], cfg.optim_wrapper['paramwise_cfg']
    assert cfg.model == ggf.model and cfg.train_dataloader == ggf.train_dataloader
    assert cfg.optim_wrapper == ggf.optim_wrapper
    assert FUSION_CONFIGS['ggf-php'] == PHP_DEMO_CONFIG


def test_the_text_blind_twin_has_no_prior_no_referent_loss_and_no_distractors(tmp_path):
    cfg = Config.fromfile(str(config_file(PHP_DEMO_CONFIG)))
    blind = text_blind(cfg.model)
    assert blind.type == 'CenterPoint'
    assert not {'heatmap_prior', 'referent_loss', 'text_encoder', 'fusion'} & set(blind)
    demo = demo_config(str(tmp_path), str(tmp_path / 'w'), 2, False, config=PHP_DEMO_CONFIG)
    assert 'frame_distractors' not in demo.train_dataloader.dataset


def test_the_replay_config_is_the_php_config_plus_the_encoder_the_replay_and_every_object():
    cfg = Config.fromfile(str(config_file(PHP_REPLAY_DEMO_CONFIG)))
    prior = cfg.model.heatmap_prior
    assert (prior.motion_map.kernel, prior.motion_map.extremes_kernel) == (3, 7)
    assert prior.motion_encoder == dict(hidden=32, features=16)
    assert prior.motion_replay == dict(capacity=4096, batch=64, loss_weight=1.0, place=True)
    assert cfg.train_dataloader.dataset.frame_distractors == OBJECT_INFOS
    php = Config.fromfile(str(config_file(PHP_DEMO_CONFIG)))
    del prior['motion_encoder'], prior['motion_replay'], prior.motion_map['extremes_kernel']
    prior.motion_map.kernel = 7
    cfg.train_dataloader.dataset.frame_distractors = True
    assert cfg.model == php.model and cfg.train_dataloader == php.train_dataloader
    assert cfg.optim_wrapper == php.optim_wrapper
    assert FUSION_CONFIGS['ggf-php-replay'] == PHP_REPLAY_DEMO_CONFIG
    demo = build_parser()._subparsers._group_actions[0].choices['demo']
    fusion = next(a for a in demo._actions if a.dest == 'fusion')
    assert tuple(fusion.choices) == tuple(FUSION_CONFIGS)  # the command line offers every config


def test_the_demo_writes_the_every_object_file_the_config_names_and_no_other(tmp_path):
    php = demo_config(str(tmp_path), str(tmp_path / 'w'), 2, True, config=PHP_DEMO_CONFIG)
    assert write_distractor_infos(php, str(tmp_path), 0) is None  # names no file
    cfg = demo_config(str(tmp_path), str(tmp_path / 'w'), 2, True, config=PHP_REPLAY_DEMO_CONFIG)
    cfg.train_dataloader.dataset.frame_distractors = 'radar_5frames/other.pkl'
    with pytest.raises(ValueError, match=r"frame_distractors='radar_5frames/other.pkl'"):
        write_distractor_infos(cfg, str(tmp_path), 0)
    blind = demo_config(str(tmp_path), str(tmp_path / 'w'), 2, False, config=PHP_REPLAY_DEMO_CONFIG)
    assert 'frame_distractors' not in blind.train_dataloader.dataset


@pytest.mark.slow
@pytest.mark.parametrize('config', [PHP_DEMO_CONFIG, PHP_REPLAY_DEMO_CONFIG])
def test_the_config_trains_on_contrastive_prompts_and_answers_counterfactual_pairs(
    tmp_path, config
):
    data = write_synthetic_set(tmp_path / 'data', 12, seed=4, prompt_sampling='contrastive')
    work = str(tmp_path / 'work')
    cfg = demo_config(data.root, work, 2, True, config=config)
    replay = config == PHP_REPLAY_DEMO_CONFIG
    assert (write_distractor_infos(cfg, data.root, 4) is not None) == replay
    short_run(cfg, data.root, work, iters=2, batch_size=4)
    with single_thread():
        runner = Talk2RadarRunner.from_cfg(cfg)
        runner.train()
    prior = runner.model.heatmap_prior
    assert isinstance(prior, PromptHeatmapPrior)
    if replay:  # its training stored pairs of referents and distractors with their place
        assert len(prior.motion_replay) > 0 and prior.replay_place
    else:
        assert prior.motion_replay is None
    with open(osp.join(work, 'last_checkpoint')) as f:
        ckpt = f.read().strip()
    with single_thread():
        res = evaluate_prompt_following(
            cfg, ckpt, data.root, 4, data.sensor, max_frames=2, prompt_sampling='contrastive'
        )
    assert res['frames'] >= 1 and res['prompts'] > 0
    assert set(res['summary']['grammar']) == set(ATTRIBUTES)
    # the set must be rebuilt with the sampling it was written with
    with pytest.raises(ValueError, match='prompt sampling'), single_thread():
        evaluate_prompt_following(cfg, ckpt, data.root, 4, data.sensor, max_frames=2)
