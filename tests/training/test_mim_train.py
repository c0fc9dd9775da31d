"""``mim train mmdet3d CONFIG`` (openmim, which runs mmdet3d's own ``tools/train.py``) trains a
repository config with the plugin loaded from the config's ``custom_imports`` alone: nothing of
the tests is imported or put on the path of these runs.

The config is ``t2r_plugin.config_files.DEMO_CONFIG`` (T-RadarNet at demo size on the
Talk2Radar dataset base), pointed at the synthetic set and cut to one iteration of one sample
(and a validation of two samples) with ``--cfg-options``, as a user would; ``--resume`` then
continues it to a second.

Also checked, because both need ``t2r_plugin.compat`` on this stack: ``--resume`` in a fresh
process (loading an mmengine checkpoint before any HistoryBuffer exists) and
``--launcher pytorch --gpus 2`` on a CPU-only torch (mmengine's ``init_dist`` and DDP
wrapper).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from t2r_plugin.config_files import DEMO_CONFIG
from tests import REPO
from tests.training.train_setup import load_checkpoint, run_command, subprocess_env, tail, venv_bin

pytestmark = pytest.mark.slow

CONFIG = REPO / 'configs' / DEMO_CONFIG
TIMEOUT_S = 300


def user_env(threads: int) -> dict:
    env = subprocess_env(threads=threads)
    env.pop('PYTHONPATH')  # the plugin comes from the installed package, as for a user
    return env


def data_options(root: Path, iters: int) -> list:
    return [
        f'data_root={root}',  # the one key for the data (configs/README.md)
        f'train_cfg.max_iters={iters}',
        'train_dataloader.batch_size=1',
        'val_dataloader.dataset.indices=2',  # the validation after the last iteration: 2 samples
        'default_hooks.logger.interval=1',
    ]


def mim_train(root: Path, work_dir: Path, iters: int, *args: str, cwd: Path, threads: int = 1):
    cmd = [
        venv_bin('mim'),
        'train',
        'mmdet3d',
        str(CONFIG),
        '--work-dir',
        str(work_dir),
        *args,
        '--cfg-options',
        *data_options(root, iters),
    ]
    return run_command(cmd, timeout=TIMEOUT_S, env=user_env(threads), cwd=cwd)


def assert_text_conditioned_checkpoint(path: Path, iters: int) -> None:
    ckpt = load_checkpoint(path)
    assert ckpt['meta']['iter'] == iters
    keys = ckpt['state_dict'].keys()
    # The plugin's text-conditioned detector was built and trained, not a stock one; its frozen
    # text encoder is rebuilt from its name, not saved (t2r_plugin.models.frozen_weights).
    assert any(k.startswith('text_fusion.') for k in keys)
    assert not any(k.startswith('text_encoder.encoder.') for k in keys)
    assert 'omitted_frozen_weights' in ckpt['state_dict']._metadata['text_encoder']


def test_mim_train_trains_a_repository_config_with_the_plugin_and_resumes(synthetic_set, tmp_path):
    work_dir = tmp_path / 'mim'
    result = mim_train(Path(synthetic_set.root), work_dir, 1, cwd=tmp_path)
    out = result.stdout
    assert result.returncode == 0, tail(out)
    assert 'Training command is' in out and '.mim/tools/train.py' in out
    assert "type='TextConditioned3DDetector'" in out  # the config as the runner got it
    assert 'Iter(train) [1/1]' in out, tail(out)
    assert_text_conditioned_checkpoint(work_dir / 'iter_1.pth', 1)

    # `mim train ... --resume` in a fresh process continues from iter_1.pth.
    resumed = mim_train(Path(synthetic_set.root), work_dir, 2, '--resume', cwd=tmp_path)
    assert resumed.returncode == 0, tail(resumed.stdout)
    assert f'Auto resumed from the latest checkpoint {work_dir / "iter_1.pth"}' in resumed.stdout
    assert 'Iter(train) [2/2]' in resumed.stdout and 'Iter(train) [1/2]' not in resumed.stdout
    assert_text_conditioned_checkpoint(work_dir / 'iter_2.pth', 2)


def test_mim_train_pytorch_launcher_with_two_processes_on_cpu(synthetic_set, tmp_path):
    work_dir = tmp_path / 'mim'
    result = mim_train(
        Path(synthetic_set.root),
        work_dir,
        2,
        '--launcher',
        'pytorch',
        '--gpus',
        '2',
        cwd=tmp_path,
        threads=1,
    )
    assert result.returncode == 0, tail(result.stdout)
    assert 'torch.distributed.launch' in result.stdout  # what mim runs for --launcher pytorch
    assert 'Distributed training: True' in result.stdout
    assert 'Iter(train) [2/2]' in result.stdout, tail(result.stdout)
    assert_text_conditioned_checkpoint(work_dir / 'iter_2.pth', 2)
