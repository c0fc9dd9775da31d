"""projects/GGFDetector: a custom detector importing GatedGraphFusion, trained with mmengine's
Runner for a few iterations on a synthetic Talk2Radar set written to disk, then evaluated."""

import importlib
from pathlib import Path

import torch
from mmengine.config import Config
from mmengine.runner import Runner

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.models import GatedGraphFusion
from tests import REPO

CONFIG = REPO / (
    'projects/GGFDetector/configs/'
    'ggf-detector_pillar032_second_secfpn_ggf_minilm_1xb4-cosine-40e_talk2radar-radar5.py'
)


def small_run_config(root, work_dir, iters):
    cfg = Config.fromfile(str(CONFIG))
    cfg.work_dir = str(work_dir)
    for split in ('train', 'val', 'test'):
        loader = cfg[f'{split}_dataloader']
        loader.dataset.data_root = str(root) + '/'
        loader.num_workers = 0
        loader.persistent_workers = False
        loader.batch_size = 2
    for split in ('val', 'test'):
        cfg[f'{split}_evaluator'].ann_file = str(
            root / 'radar_5frames' / f'talk2radar_infos_{split}.pkl'
        )
    # A few iterations instead of 40 epochs; evaluation after training, by runner.val().
    cfg.train_cfg = dict(type='IterBasedTrainLoop', max_iters=iters, val_begin=iters + 1)
    cfg.param_scheduler = [dict(type='ConstantLR', factor=1.0, by_epoch=False)]
    cfg.default_hooks.checkpoint = dict(type='CheckpointHook', interval=iters, by_epoch=False)
    cfg.default_hooks.logger = dict(type='LoggerHook', interval=1)
    cfg.log_processor = dict(type='LogProcessor', window_size=1, by_epoch=False)
    return cfg


def test_custom_detector_imports_gated_graph_fusion(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO))
    module = importlib.import_module('projects.GGFDetector.ggf_detector.ggf_detector')
    assert module.GatedGraphFusion is GatedGraphFusion
    text = CONFIG.read_text()
    assert "'projects.GGFDetector.ggf_detector'" in text and "type='GGFDetector'" in text


def test_trains_a_few_iterations_on_the_synthetic_set(synthetic_set, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(REPO))  # configs import `projects.GGFDetector...`
    iters = 4
    cfg = small_run_config(Path(synthetic_set.root), tmp_path / 'work', iters)
    runner = Runner.from_cfg(cfg)
    model = runner.model
    assert type(model).__name__ == 'GGFDetector'
    assert all(isinstance(m, GatedGraphFusion) for m in model.ggf) and len(model.ggf) == 3
    before = [p.detach().clone() for p in model.ggf.parameters()]

    runner.train()

    losses = runner.message_hub.get_scalar('train/loss').data[0]
    assert len(losses) == iters and all(torch.isfinite(torch.tensor(losses)))
    assert losses[-1] < losses[0], losses  # it learns
    assert all(not torch.equal(a, b) for a, b in zip(before, model.ggf.parameters(), strict=True))
    assert (tmp_path / 'work' / f'iter_{iters}.pth').is_file()

    metrics = runner.val()
    assert 'Talk2Radar/EAA/mAP_3d_R11' in metrics and 'Talk2Radar/DCA/mAP_3d_R11' in metrics
    assert all(
        0.0 <= metrics[f'Talk2Radar/EAA/{c}_3d_R11'] <= 100.0
        for c in ('Car', 'Pedestrian', 'Cyclist')
    )
