"""Resume: a run interrupted mid-epoch and resumed from its last checkpoint in a fresh process
(``tools/train.py CONFIG --resume``, what ``mim train mmdet3d CONFIG --resume`` runs) continues
exactly where the uninterrupted run is at that point: same iteration and epoch, same learning
rate on the cosine, same AdamW state, and then the same losses, data order and weights.

The pipeline has no random augmentation here: mmengine checkpoints the model, optimizer,
schedulers, message hub and the sampler's seed, but not the random generators of the process
and the data workers, so a resumed run draws other flips and rotations than the uninterrupted
one would have (the data order does continue: the sampler reshuffles from seed + epoch).
docs/training.md says so.
"""

from __future__ import annotations

import pytest
import torch

from t2r_plugin.testing import single_thread
from tests.training.recorder import InterruptedRun, load_records
from tests.training.train_setup import (
    TRAIN_SCRIPT,
    dump_config,
    load_checkpoint,
    recorder_of,
    run_command,
    subprocess_env,
    tail,
    train_in_process,
    training_config,
    venv_bin,
)

pytestmark = pytest.mark.slow

SAMPLES, BATCH, EPOCHS = 4, 2, 3  # 2 iterations per epoch, 6 in all
ITERS_PER_EPOCH = SAMPLES // BATCH
CRASH_AFTER = 5  # first iteration of epoch 3: the last checkpoint is epoch_2.pth (iter 4)
RTOL = 1e-5  # same data, weights and one math thread each: the runs agree to rounding


def resume_config(root, work_dir, **kwargs):
    cfg = training_config(
        root, work_dir, batch_size=BATCH, max_epochs=EPOCHS, random_augment=False, **kwargs
    )
    cfg.train_dataloader.dataset.indices = SAMPLES
    return cfg


load = load_checkpoint


def assert_same_tree(a, b, path='optimizer'):
    if isinstance(a, torch.Tensor):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=lambda m: f'{path}: {m}')
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            assert_same_tree(a[k], b[k], f'{path}.{k}')
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_tree(x, y, f'{path}[{i}]')
    else:
        assert a == b, f'{path}: {a!r} != {b!r}'


def test_interrupted_run_resumes_with_same_iteration_lr_and_optimizer_state(
    synthetic_set, tmp_path
):
    with single_thread():
        reference = recorder_of(
            train_in_process(resume_config(synthetic_set.root, tmp_path / 'reference'))
        ).record
        run_dir = tmp_path / 'run'
        with pytest.raises(InterruptedRun):
            train_in_process(resume_config(synthetic_set.root, run_dir, fail_at_iter=CRASH_AFTER))
    assert len(reference['iters']) == EPOCHS * ITERS_PER_EPOCH
    assert sorted(p.name for p in run_dir.glob('*.pth')) == ['epoch_1.pth', 'epoch_2.pth']
    assert (run_dir / 'last_checkpoint').read_text().strip() == str(run_dir / 'epoch_2.pth')
    interrupted = load_records(run_dir)[0]
    assert len(interrupted['iters']) == CRASH_AFTER

    # Resume in a fresh process, with the same config and work dir (as after a crash).
    config = dump_config(
        resume_config(synthetic_set.root, run_dir, save_start_optimizer=True),
        tmp_path / 'resume.py',
    )
    result = run_command(
        [venv_bin('python'), str(TRAIN_SCRIPT), str(config), '--resume'],
        timeout=240,
        env=subprocess_env(threads=1),
        cwd=tmp_path,
    )
    assert result.returncode == 0, tail(result.stdout)
    assert f'Auto resumed from the latest checkpoint {run_dir / "epoch_2.pth"}' in result.stdout
    resumed = load_records(run_dir)[0]

    # Same iteration and epoch as the checkpoint ...
    checkpoint = load(run_dir / 'epoch_2.pth')
    done = 2 * ITERS_PER_EPOCH
    assert checkpoint['meta']['iter'] == done and checkpoint['meta']['epoch'] == 2
    assert resumed['start_iter'] == done and resumed['start_epoch'] == 2
    assert [it['iter'] for it in resumed['iters']] == list(range(done, EPOCHS * ITERS_PER_EPOCH))
    # ... the learning rate the uninterrupted run used for its next step ...
    assert resumed['start_lr'] == pytest.approx(reference['iters'][done]['lr'], rel=1e-12)
    assert resumed['start_lr'] == pytest.approx(interrupted['iters'][done]['lr'], rel=1e-12)
    assert resumed['start_lr'] < reference['iters'][0]['lr']  # the cosine has moved on
    # ... and exactly the optimizer state of the checkpoint (AdamW step, moments, lr).
    start_optimizer = load(run_dir / 'start_optimizer_rank0.pth')
    assert_same_tree(start_optimizer, checkpoint['optimizer'])
    steps = {int(s['step']) for s in start_optimizer['state'].values()}
    assert steps == {done}

    # Then it continues like the uninterrupted run: data order, losses, lr, final weights.
    for got, want in zip(resumed['iters'], reference['iters'][done:], strict=True):
        assert got['prompt_ids'] == want['prompt_ids']
        assert got['lr'] == pytest.approx(want['lr'], rel=1e-12)
        for key, value in want['losses'].items():
            assert got['losses'][key] == pytest.approx(value, rel=RTOL, abs=1e-7), key
    final = load(run_dir / f'epoch_{EPOCHS}.pth')
    want = load(tmp_path / 'reference' / f'epoch_{EPOCHS}.pth')
    assert final['meta']['iter'] == want['meta']['iter'] == EPOCHS * ITERS_PER_EPOCH
    for name, value in want['state_dict'].items():
        torch.testing.assert_close(
            final['state_dict'][name],
            value,
            rtol=RTOL,
            atol=1e-7,
            msg=lambda m, name=name: f'{name}: {m}',
        )
