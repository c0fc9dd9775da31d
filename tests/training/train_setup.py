"""Small Talk2Radar training configs on the synthetic set, shared by the training tests.

A config here is the real thing shrunk: it inherits the repository's bases exactly as a
training config in ``configs/`` does (model ``configs/_base_/models/
pointpillars_hv_secfpn_ggf_talk2radar.py``: the text-conditioned PointPillars on the Talk2Radar
dataset base, its radar range, 7 features and 10 points per pillar; schedule
``adamw-cosine-80e.py``; ``default_runtime.py``). Only the pillars are coarser
(0.64 m: an 80 x 80 grid instead of the paper's 320 x 320) so that a step takes about a
second on two shared CPU cores; every module and code path stays.

The data is the test session's synthetic set (``synthetic_set`` in ``tests/conftest.py``),
trained on its release-layout info files: one prompt per frame, as in the published
Talk2Radar.

Multi-process runs on CPU rely on ``t2r_plugin.compat`` (applied when the plugin registers):
mmengine's pytorch launcher and DDP wrapper on a CPU-only torch, and checkpoints loaded in a
fresh process (``--resume``).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Union

import mmdet3d
from mmengine.config import Config

from t2r_plugin.testing import DEFAULT_SENSOR, RELEASE_INFO_DIR, set_pillar_size
from tests import REPO

SCHEDULE_BASE = REPO / 'configs/_base_/schedules/adamw-cosine-80e.py'
RUNTIME_BASE = REPO / 'configs/_base_/default_runtime.py'
MODEL_BASE = REPO / 'configs/_base_/models/pointpillars_hv_secfpn_ggf_talk2radar.py'
#: mmdet3d's own training script, which `mim train mmdet3d` runs as well.
TRAIN_SCRIPT = Path(mmdet3d.__file__).parent / '.mim' / 'tools' / 'train.py'
#: Training info file, relative to the data root (one prompt per frame).
TRAIN_INFOS = f'{DEFAULT_SENSOR}/{RELEASE_INFO_DIR}/talk2radar_infos_train.pkl'

#: The random transforms of the base train pipeline (dropped by ``random_augment=False``).
RANDOM_TRANSFORMS = ('PromptAwareRandomFlip3D', 'PromptAwareGlobalRotScaleTrans', 'PointShuffle')
#: The module of `TrainingRecorderHook`, imported by the configs next to the plugin.
RECORDER_MODULE = 'tests.training.recorder'


def training_config(
    data_root: Union[str, Path],
    work_dir: Path,
    *,
    voxel: float = 0.64,
    batch_size: int = 2,
    num_workers: int = 0,
    persistent_workers: bool = False,
    max_epochs: int = 1,
    shuffle: bool = True,
    random_augment: bool = True,
    seed: int = 0,
    deterministic: bool = False,
    record: bool = True,
    fail_at_iter: Optional[int] = None,
    save_start_optimizer: bool = False,
    log_interval: int = 1,
) -> Config:
    """A training config for the synthetic set at ``data_root`` (see the module docstring).

    Validation is off (the metric has its own tests); checkpoints are written every epoch.

    Args:
        data_root: Root of a `t2r_plugin.testing.SyntheticSet` written with
            ``release_infos=True`` (the session's ``synthetic_set`` or a copy of it).
        work_dir: Run directory.
        voxel: Pillar size in metres.
        batch_size: Samples per process and iteration.
        num_workers: Data loader workers per process.
        persistent_workers: Keep the workers between epochs (needs ``num_workers > 0``).
        max_epochs: Epochs to train.
        shuffle: Shuffle the training samples (seeded).
        random_augment: Keep the base pipeline's random flip / rotation / shuffle.
        seed: ``randomness.seed``.
        deterministic: ``randomness.deterministic``.
        record: Add `TrainingRecorderHook` (``record_rank<R>.json`` in the work dir).
        fail_at_iter: Make the recorder end the run at this iteration.
        save_start_optimizer: Make the recorder save the optimizer state training starts from.
        log_interval: Logger interval in iterations.
    """
    cfg = _load_with_bases([MODEL_BASE, SCHEDULE_BASE, RUNTIME_BASE], work_dir)
    set_pillar_size(cfg.model, voxel)
    cfg.work_dir = str(work_dir)
    # Unique names: several runners in one test process must not share their logger and
    # visualizer instances (mmengine keys both by name).
    cfg.experiment_name = f'{work_dir.name}_{uuid.uuid4().hex[:8]}'
    cfg.visualizer.pop('name', None)

    loader = cfg.train_dataloader
    loader.update(
        batch_size=batch_size, num_workers=num_workers, persistent_workers=persistent_workers
    )
    loader.sampler.shuffle = shuffle
    loader.dataset.data_root = str(data_root)
    loader.dataset.ann_file = TRAIN_INFOS
    if not random_augment:
        loader.dataset.pipeline = [
            t for t in loader.dataset.pipeline if t['type'] not in RANDOM_TRANSFORMS
        ]
    cfg.train_cfg = dict(type='EpochBasedTrainLoop', max_epochs=max_epochs, val_interval=1000)
    # The cosine spans the run: the learning rate really changes from iteration to iteration.
    cfg.param_scheduler[0].update(T_max=max_epochs, end=max_epochs)
    for key in (
        'val_dataloader',
        'val_cfg',
        'val_evaluator',
        'test_dataloader',
        'test_cfg',
        'test_evaluator',
    ):
        cfg[key] = None
    cfg.default_hooks.logger.interval = log_interval
    cfg.default_hooks.checkpoint.max_keep_ckpts = -1
    cfg.randomness = dict(seed=seed, diff_rank_seed=False, deterministic=deterministic)

    imports = ['t2r_plugin']
    if record:
        imports.append(RECORDER_MODULE)
        cfg.custom_hooks = [
            dict(
                type='TrainingRecorderHook',
                fail_at_iter=fail_at_iter,
                save_start_optimizer=save_start_optimizer,
            )
        ]
    cfg.custom_imports = dict(imports=imports, allow_failed_imports=False)
    return cfg


def _load_with_bases(bases: Sequence[Path], work_dir: Path) -> Config:
    """The merge of ``bases``, as mmengine resolves ``_base_`` (from a stub config file)."""
    work_dir.mkdir(parents=True, exist_ok=True)
    stub = work_dir / '_bases.py'
    stub.write_text(f'_base_ = {[str(b) for b in bases]!r}\n')
    return Config.fromfile(str(stub))


def dump_config(cfg: Config, path: Path) -> Path:
    """Write ``cfg`` as a self-contained Python config file."""
    cfg.dump(str(path))
    return path


def subprocess_env(threads: int = 1) -> Dict[str, str]:
    """Environment of training subprocesses: the repository importable (for the recorder and
    configs' ``custom_imports``), offline Hugging Face, ``threads`` math threads each."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(REPO)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
    )
    env.update(
        HF_HUB_OFFLINE='1',
        TRANSFORMERS_OFFLINE='1',
        OMP_NUM_THREADS=str(threads),
        MKL_NUM_THREADS=str(threads),
        PYTHONUNBUFFERED='1',
    )
    return env


def free_port() -> int:
    """A TCP port nobody listens on right now (for torchrun's rendezvous)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def venv_bin(name: str) -> str:
    """An executable next to the running interpreter (torchrun, mim)."""
    return str(Path(sys.executable).parent / name)


def torchrun_command(config: Path, nproc: int, port: int, *args: str) -> List[str]:
    """``torchrun --nproc-per-node N tools/train.py CONFIG --launcher pytorch ...``."""
    return [
        venv_bin('torchrun'),
        f'--nproc-per-node={nproc}',
        '--master-addr=127.0.0.1',
        f'--master-port={port}',
        str(TRAIN_SCRIPT),
        str(config),
        '--launcher',
        'pytorch',
        *args,
    ]


def tail(text: str, lines: int = 60) -> str:
    """The last ``lines`` lines of ``text``."""
    return '\n'.join(text.splitlines()[-lines:])


def run_command(
    cmd: Sequence[str],
    timeout: float,
    env: Optional[Dict[str, str]] = None,
    cwd: Optional[Path] = None,
) -> subprocess.CompletedProcess:
    """Run ``cmd`` (stdout and stderr together); a run past ``timeout`` seconds is a hang:
    it is terminated (SIGTERM, which torchrun passes on to its workers, then SIGKILL) and
    reported with the end of its output."""
    proc = subprocess.Popen(
        list(cmd),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=cwd,
        start_new_session=True,
    )
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            out, _ = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
        raise AssertionError(
            f'{" ".join(map(str, cmd[:3]))} ... still running after {timeout} s '
            f'(hang); last output:\n{tail(out)}'
        ) from None
    return subprocess.CompletedProcess(list(cmd), proc.returncode, out, None)


def train_in_process(cfg: Config):
    """Build a Runner from ``cfg`` in this process and train; returns the runner.

    ``custom_imports`` are imported first, as ``Config.fromfile`` does for a config file."""
    from mmengine.runner import Runner
    from mmengine.utils import import_modules_from_strings

    if cfg.get('custom_imports'):
        import_modules_from_strings(**cfg.custom_imports)
    runner = Runner.from_cfg(cfg)
    runner.train()
    return runner


def load_checkpoint(path: Path) -> dict:
    """An mmengine checkpoint read with ``weights_only=True`` semantics on every tested torch
    (``t2r_plugin.compat.load_weights_file``: exactly what mmengine pickles is allowlisted)."""
    from t2r_plugin.compat import load_weights_file

    return load_weights_file(path, map_location='cpu')


def recorder_of(runner):
    """The `TrainingRecorderHook` of a runner."""
    from tests.training.recorder import TrainingRecorderHook

    return next(h for h in runner.hooks if isinstance(h, TrainingRecorderHook))
