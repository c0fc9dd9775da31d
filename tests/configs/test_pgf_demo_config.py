"""The PGF T-RadarNet demo config: the GGF demo with PlaceGatedFusion on every stage; it trains
a couple of iterations on the synthetic set and the counterfactual evaluation runs on the
checkpoint. FrameGroupedSampler keeps the prompts of a frame together."""

import os.path as osp

import pytest
from mmdet3d.registry import DATASETS
from mmengine.config import Config
from mmengine.registry import init_default_scope

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from t2r_plugin.datasets.samplers import FrameGroupedSampler
from t2r_plugin.demo import PGF_DEMO_CONFIG, demo_config
from t2r_plugin.engine.runner import Talk2RadarRunner, apply_data_root
from t2r_plugin.evaluation.functional.prompt_following import ATTRIBUTES, evaluate_prompt_following
from t2r_plugin.models import PlaceGatedFusion
from t2r_plugin.testing import short_run, single_thread


def test_the_config_names_pgf_on_every_stage_and_otherwise_is_the_ggf_demo():
    cfg = Config.fromfile(str(config_file(PGF_DEMO_CONFIG)))
    stage = cfg.model.fusion.stage
    assert stage.type == 'PlaceGatedFusion'
    assert stage.point_cloud_range == cfg.point_cloud_range
    ggf = Config.fromfile(str(config_file(DEMO_CONFIG)))
    cfg.model.fusion.stage = ggf.model.fusion.stage
    assert cfg.model == ggf.model and cfg.train_dataloader == ggf.train_dataloader


def test_frame_grouped_sampler_keeps_the_prompts_of_a_frame_together(synthetic_set):
    cfg = demo_config(synthetic_set.root, '/unused', 2, True, config=PGF_DEMO_CONFIG)
    apply_data_root(cfg)  # as Talk2RadarRunner does: the demo config names the top-level one
    init_default_scope('mmdet3d')
    dataset = DATASETS.build(cfg.train_dataloader.dataset)
    sampler = FrameGroupedSampler(dataset, seed=0)
    order = list(sampler)
    assert sorted(order) == list(range(len(dataset)))
    frames = [dataset.get_data_info(i)['frame_id'] for i in order]
    runs = [f for k, f in enumerate(frames) if k == 0 or f != frames[k - 1]]
    assert len(runs) == len(set(frames))  # every frame's prompts in one run
    assert max(frames.count(f) for f in set(frames)) >= 2
    sampler.set_epoch(1)
    assert list(sampler) != order


@pytest.mark.slow
def test_the_config_trains_and_its_checkpoint_answers_counterfactual_pairs(synthetic_set, tmp_path):
    cfg = demo_config(synthetic_set.root, str(tmp_path), 2, True, config=PGF_DEMO_CONFIG)
    short_run(cfg, synthetic_set.root, str(tmp_path), iters=2, batch_size=4)
    with single_thread():
        runner = Talk2RadarRunner.from_cfg(cfg)
        runner.train()
    fusions = runner.model.text_fusion.fusions
    assert len(fusions) == 3 and all(isinstance(f, PlaceGatedFusion) for f in fusions)
    with open(osp.join(str(tmp_path), 'last_checkpoint')) as f:
        ckpt = f.read().strip()  # the one checkpoint of the run, saved at its end
    assert osp.isfile(ckpt)
    with single_thread():
        res = evaluate_prompt_following(
            cfg,
            ckpt,
            synthetic_set.root,
            synthetic_set.seed,
            synthetic_set.sensor,
            max_frames=1,
            prompts_per_frame=synthetic_set.prompts_per_frame,
        )
    assert res['frames'] == 1 and res['prompts'] > 0
    assert set(res['summary']['grammar']) == set(ATTRIBUTES)
