"""Data loading for training: worker processes, persistent workers, corrupt files.

* Everything a data-loader worker receives pickles: the dataset with the full prompt-aware
  train pipeline (workers started with ``spawn`` or ``forkserver`` get it pickled; ``fork``,
  our runtime's default, inherits it), and the text encoder with its tokenizer (pickled by
  ``copy.deepcopy`` in EMA or model copies).
* Training with two ``spawn`` workers and ``persistent_workers=True`` over two epochs sees the
  same samples in the same order and gives the same losses as loading in the main process.
* A corrupt point file in the middle of an epoch ends training with an error that names the
  file (raised by ``LoadTalk2RadarPoints`` inside a worker, re-raised by the data loader in
  the training process) after the iterations before it, within a timeout: not a hang.
"""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from mmdet3d.registry import DATASETS, MODELS
from mmengine.registry import init_default_scope

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.testing import single_thread
from tests.training.recorder import load_records
from tests.training.train_setup import (
    TRAIN_SCRIPT,
    dump_config,
    recorder_of,
    run_command,
    subprocess_env,
    tail,
    train_in_process,
    training_config,
    venv_bin,
)

PROMPTS = [
    'the car on the left moving away from us',
    'a pedestrian closer than 15 m',
    'the cyclist approaching on the right at about 4 m/s',
]


def build_train_dataset(root: Path, tmp_path: Path):
    init_default_scope('mmdet3d')
    cfg = training_config(root, tmp_path / 'unused', record=False)
    return DATASETS.build(cfg.train_dataloader.dataset)


def sample_with_seed(dataset, index: int, seed: int) -> dict:
    np.random.seed(seed)  # flip / rotation / scaling draw from numpy,
    torch.manual_seed(seed)  # the point shuffle from torch
    return dataset[index]


def test_train_dataset_with_prompt_aware_pipeline_pickles(synthetic_set, tmp_path):
    dataset = build_train_dataset(synthetic_set.root, tmp_path)
    clone = pickle.loads(pickle.dumps(dataset))
    assert len(clone) == len(dataset)
    assert [type(t).__name__ for t in clone.pipeline.transforms] == [
        type(t).__name__ for t in dataset.pipeline.transforms
    ]
    for index in (0, len(dataset) // 2, len(dataset) - 1):
        want = sample_with_seed(dataset, index, seed=index)
        got = sample_with_seed(clone, index, seed=index)
        torch.testing.assert_close(got['inputs']['points'], want['inputs']['points'])
        assert got['data_samples'].metainfo['prompt'] == want['data_samples'].metainfo['prompt']
        torch.testing.assert_close(
            got['data_samples'].gt_instances_3d.bboxes_3d.tensor,
            want['data_samples'].gt_instances_3d.bboxes_3d.tensor,
        )


def test_text_encoder_and_tokenizer_pickle_and_deepcopy():
    encoder = MODELS.build(dict(type='HFTextEncoder', max_length=30))
    want = encoder(PROMPTS)
    tokenizer = pickle.loads(pickle.dumps(encoder.tokenizer))
    ids, mask = tokenizer(PROMPTS, torch.device('cpu'))
    want_ids, want_mask = encoder.tokenizer(PROMPTS, torch.device('cpu'))
    assert torch.equal(ids, want_ids) and torch.equal(mask, want_mask)
    for clone in (pickle.loads(pickle.dumps(encoder)), copy.deepcopy(encoder)):
        got = clone(PROMPTS)
        torch.testing.assert_close(got.tokens, want.tokens)
        torch.testing.assert_close(got.pooled, want.pooled)


@pytest.mark.slow
def test_spawned_persistent_workers_train_like_the_main_process(synthetic_set, tmp_path):
    def run(name, **loader):
        cfg = training_config(
            synthetic_set.root,
            tmp_path / name,
            batch_size=2,
            max_epochs=2,
            random_augment=False,
            **loader,
        )
        cfg.train_dataloader.dataset.indices = 4
        if loader.get('num_workers'):
            # spawn: the workers get the dataset pickled, as on macOS / Windows
            cfg.train_dataloader.multiprocessing_context = 'spawn'
        with single_thread():
            runner = train_in_process(cfg)
        return runner, recorder_of(runner).record

    runner, with_workers = run('workers', num_workers=2, persistent_workers=True)
    loader = runner.train_dataloader
    assert loader.num_workers == 2 and loader.persistent_workers
    assert loader.multiprocessing_context.get_start_method() == 'spawn'
    _, in_main = run('main', num_workers=0)

    per_epoch = [
        [pid for it in with_workers['iters'] if it['epoch'] == e for pid in it['prompt_ids']]
        for e in (0, 1)
    ]
    assert all(sorted(ids) == sorted(per_epoch[0]) and len(set(ids)) == 4 for ids in per_epoch)
    assert per_epoch[0] != per_epoch[1]  # reshuffled for epoch 2 through the sampler's epoch
    assert [it['prompt_ids'] for it in with_workers['iters']] == [
        it['prompt_ids'] for it in in_main['iters']
    ]
    for got, want in zip(with_workers['iters'], in_main['iters'], strict=True):
        assert got['losses'] == want['losses']


@pytest.mark.slow
def test_corrupt_point_file_mid_epoch_is_reported_with_its_name(synthetic_set_copy, tmp_path):
    root = synthetic_set_copy.root
    dataset = build_train_dataset(root, tmp_path)
    batch, bad_index = 2, 4  # the third batch, in the sampler's unshuffled order
    bad_file = Path(dataset.get_data_info(bad_index)['lidar_points']['lidar_path'])
    bad_file.write_bytes(bad_file.read_bytes()[:-5])  # a truncated file

    work_dir = tmp_path / 'run'
    cfg = training_config(
        root,
        work_dir,
        batch_size=batch,
        shuffle=False,
        num_workers=2,
        persistent_workers=True,
        random_augment=False,
    )
    cfg.train_dataloader.dataset.indices = 8
    config = dump_config(cfg, tmp_path / 'corrupt.py')
    result = run_command(
        [venv_bin('python'), str(TRAIN_SCRIPT), str(config)],
        timeout=240,
        env=subprocess_env(threads=1),
        cwd=tmp_path,
    )

    assert result.returncode != 0, tail(result.stdout)
    message = f'{bad_file}: size'
    assert message in result.stdout and 'truncated file' in result.stdout, tail(result.stdout)
    assert f'{InvalidInputError.__name__}' in result.stdout
    record = load_records(work_dir)[0]
    assert len(record['iters']) == bad_index // batch  # the batches before it trained
    assert not list(work_dir.glob('*.pth'))
