"""The GGF + Prompt Heatmap Prior demo config: the GGF demo with ``heatmap_prior`` on the head;
it trains a couple of iterations on a contrastive synthetic set, the counterfactual evaluation
runs on its checkpoint, and its text-blind twin drops the prior with the text."""

import os.path as osp

import pytest
from mmengine.config import Config

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.config_files import DEMO_CONFIG, PHP_DEMO_CONFIG, config_file
from t2r_plugin.demo import FUSION_CONFIGS, demo_config, text_blind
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


@pytest.mark.slow
def test_the_config_trains_on_contrastive_prompts_and_answers_counterfactual_pairs(tmp_path):
    data = write_synthetic_set(tmp_path / 'data', 12, seed=4, prompt_sampling='contrastive')
    work = str(tmp_path / 'work')
    cfg = demo_config(data.root, work, 2, True, config=PHP_DEMO_CONFIG)
    short_run(cfg, data.root, work, iters=2, batch_size=4)
    with single_thread():
        runner = Talk2RadarRunner.from_cfg(cfg)
        runner.train()
    assert isinstance(runner.model.heatmap_prior, PromptHeatmapPrior)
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
