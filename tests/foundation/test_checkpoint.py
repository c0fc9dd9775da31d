"""mmengine checkpoints load and resume under ``weights_only=True``; foreign globals do not.

On torch >= 2.6 that is torch's own loader (weights-only by default) with the plugin's
allowlist; on torch 2.1 (the openmmlab-2.1 stack), whose loader takes no extra globals and
unpickles everything by default, it is ``compat.load_weights_file`` and mmengine's local loader
routed through it. ``load_weights_file`` is the reader on both.
"""

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from mmengine.model import BaseModel
from mmengine.runner import Runner
from mmengine.runner.checkpoint import load_checkpoint
from torch.utils.data import Dataset

import t2r_plugin.registration  # noqa: F401  (registers the plugin: compat allowlists the globals)
from t2r_plugin.compat import (
    load_weights_file,
    load_weights_file_restricted,
    torch_has_safe_globals,
)


class TinyRegressor(BaseModel):
    """y = Wx + b trained with MSE; small enough for a few CPU iterations."""

    def __init__(self):
        super().__init__()
        self.linear = torch.nn.Linear(4, 1)

    def forward(self, inputs, targets=None, mode='tensor'):
        pred = self.linear(torch.stack(inputs) if isinstance(inputs, list) else inputs)
        if mode == 'loss':
            tgt = torch.stack(targets) if isinstance(targets, list) else targets
            return dict(loss=torch.nn.functional.mse_loss(pred, tgt))
        return pred


class LinearData(Dataset):
    def __init__(self, n=32):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(n, 4, generator=g)
        self.y = self.x.sum(1, keepdim=True)

    def __len__(self):
        return len(self.x)

    def __getitem__(self, i):
        return dict(inputs=self.x[i], targets=self.y[i])


def make_runner(work_dir: Path, max_iters: int, resume: bool = False, load_from=None) -> Runner:
    return Runner(
        model=TinyRegressor(),
        work_dir=str(work_dir),
        train_dataloader=dict(
            dataset=LinearData(),
            batch_size=4,
            sampler=dict(type='DefaultSampler', shuffle=True),
            collate_fn=dict(type='default_collate'),
        ),
        optim_wrapper=dict(optimizer=dict(type='AdamW', lr=1e-2)),
        param_scheduler=dict(type='CosineAnnealingLR', T_max=max_iters, by_epoch=False),
        train_cfg=dict(by_epoch=False, max_iters=max_iters),
        default_hooks=dict(
            checkpoint=dict(type='CheckpointHook', interval=3, by_epoch=False),
            logger=dict(type='LoggerHook', interval=1),
        ),
        randomness=dict(seed=0),
        resume=resume,
        load_from=load_from,
        default_scope='mmengine',
    )


def test_runner_checkpoint_resumes_with_weights_only(tmp_path):
    first = make_runner(tmp_path, max_iters=3)
    first.train()
    ckpt = tmp_path / 'iter_3.pth'
    assert ckpt.is_file()

    # the safe loader accepts exactly what mmengine wrote.
    state = load_weights_file(ckpt)
    assert state['meta']['iter'] == 3
    assert 'message_hub' in state and 'optimizer' in state

    second = make_runner(tmp_path, max_iters=6, resume=True, load_from=str(ckpt))
    second.train()
    assert second.iter == 6
    # the resumed run started at the saved iteration: the scheduler kept counting from 3
    assert second.message_hub.get_info('iter') == 5  # index of the last iteration run
    resumed = load_weights_file(tmp_path / 'iter_6.pth')
    assert resumed['meta']['iter'] == 6
    assert not (tmp_path / 'iter_6.pth').samefile(ckpt)


def test_mmengine_checkpoint_needs_the_allowlist(tmp_path):
    """Without the plugin's allowlist the same checkpoint is refused (the fix is real)."""
    runner = make_runner(tmp_path, max_iters=3)
    runner.train()
    script = textwrap.dedent(f"""
        import pickle, torch
        try:
            torch.load({str(tmp_path / 'iter_3.pth')!r}, map_location='cpu', weights_only=True)
        except pickle.UnpicklingError as err:
            print('REFUSED', str(err).splitlines()[0])
        else:
            print('LOADED')
    """)
    out = subprocess.run(
        [sys.executable, '-c', script], capture_output=True, text=True, check=True
    ).stdout
    assert 'REFUSED' in out


class Foreign:
    """A class that is not on any allowlist; unpickling it would run arbitrary code."""

    def __reduce__(self):
        return (os.system, ('echo pwned',))


def test_checkpoint_with_foreign_callable_is_refused(tmp_path):
    bad = tmp_path / 'bad.pth'
    torch.save(dict(state_dict=dict(w=torch.zeros(1)), meta=dict(hook=Foreign())), bad)
    with pytest.raises(pickle.UnpicklingError):
        torch.load(bad, map_location='cpu', weights_only=True)
    with pytest.raises(pickle.UnpicklingError, match='GLOBAL posix.system'):
        load_weights_file(bad)
    with pytest.raises(pickle.UnpicklingError):
        load_checkpoint(TinyRegressor(), str(bad), map_location='cpu')


class SneakyAttribute:
    """Pickles as ``getattr(HistoryBuffer, '__init__')``: the allowed getattr name, wrong use."""

    def __reduce__(self):
        from mmengine.logging import HistoryBuffer

        return (getattr, (HistoryBuffer, '__init__'))


def test_checkpoint_getattr_is_limited_to_history_buffer_statistics(tmp_path):
    bad = tmp_path / 'sneaky.pth'
    torch.save(dict(meta=dict(x=SneakyAttribute())), bad)
    with pytest.raises(pickle.UnpicklingError, match='only the statistics methods'):
        load_weights_file(bad)


class BuildsTheStatistic:
    """Pickles as ``getattr(HistoryBuffer, 'min')`` followed by a BUILD that changes it."""

    def __reduce__(self):
        from mmengine.logging import HistoryBuffer

        return (getattr, (HistoryBuffer, 'min'), {'__defaults__': (1,)})


@pytest.mark.parametrize(
    'load', [load_weights_file, load_weights_file_restricted], ids=['torch', 'restricted']
)
def test_both_loaders_read_runner_checkpoints_and_refuse_code(tmp_path, load):
    """The restricted unpickler (torch 2.1's path) is checked on every torch, next to torch's."""
    from mmengine.logging import HistoryBuffer

    if load is load_weights_file and not torch_has_safe_globals():
        pytest.skip('torch < 2.4: load_weights_file is the restricted loader')
    make_runner(tmp_path, max_iters=3).train()
    state = load(tmp_path / 'iter_3.pth')
    assert state['meta']['iter'] == 3
    loss = state['message_hub']['log_scalars']['train/loss']
    assert isinstance(loss, HistoryBuffer) and len(loss.data[0]) >= 3  # (hub shared by name)
    assert loss.statistics('mean') == pytest.approx(loss.mean())
    bad = tmp_path / 'bad.pth'
    torch.save(dict(meta=dict(hook=Foreign())), bad)
    with pytest.raises(pickle.UnpicklingError, match='GLOBAL posix.system'):
        load(bad)
    torch.save(dict(meta=dict(x=SneakyAttribute())), bad)
    with pytest.raises(pickle.UnpicklingError, match='only the statistics methods'):
        load(bad)
    torch.save(dict(meta=dict(x=BuildsTheStatistic())), bad)
    with pytest.raises(pickle.UnpicklingError):
        load(bad)
    assert HistoryBuffer.min.__defaults__ == (None,)  # the allowed function was not changed


class Rot13:
    """Pickles as ``_codecs.encode('text', 'rot13')``: the bytes global with another codec."""

    def __reduce__(self):
        import codecs

        return (codecs.encode, ('text', 'rot13'))


def test_restricted_loader_decodes_bytes_as_latin1_only(tmp_path):
    path = tmp_path / 'bytes.pth'
    torch.save(dict(meta=dict(raw=bytes(range(256)))), path, pickle_protocol=2)
    assert load_weights_file_restricted(path)['meta']['raw'] == bytes(range(256))
    torch.save(dict(meta=dict(x=Rot13())), path)
    with pytest.raises(pickle.UnpicklingError, match='only latin1'):
        load_weights_file_restricted(path)


def test_fresh_process_loads_a_checkpoint_before_any_history_buffer(tmp_path):
    """`tools/train.py --resume` loads before logging anything: no HistoryBuffer exists yet."""
    runner = make_runner(tmp_path, max_iters=3)
    runner.train()
    script = textwrap.dedent(f"""
        import t2r_plugin.registration
        from t2r_plugin.compat import load_weights_file
        from mmengine.logging import HistoryBuffer
        HistoryBuffer._statistics_methods.clear()  # as in a fresh process
        state = load_weights_file({str(tmp_path / 'iter_3.pth')!r})
        print('LOADED', state['meta']['iter'])
    """)
    proc = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True)
    assert 'LOADED 3' in proc.stdout, proc.stderr[-2000:]


def test_plain_plugin_import_then_load_checkpoint_in_a_fresh_process(tmp_path):
    """``import t2r_plugin`` (light, nothing registered) then mmengine's ``load_checkpoint``.

    The checkpoint is an ordinary one written by mmengine's Runner (numpy arrays and scalars in
    its meta and message hub); the process touches no registry and imports no mmdet3d.
    """
    runner = make_runner(tmp_path, max_iters=3)
    runner.train()
    script = textwrap.dedent(f"""
        import sys
        import t2r_plugin
        import torch
        from mmengine.runner.checkpoint import load_checkpoint
        model = torch.nn.Module()
        model.linear = torch.nn.Linear(4, 1)
        state = load_checkpoint(model, {str(tmp_path / 'iter_3.pth')!r}, map_location='cpu')
        print('LOADED', state['meta']['iter'])
        print('REGISTERED', 't2r_plugin.registration' in sys.modules, 'mmdet3d' in sys.modules)
    """)
    proc = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True)
    assert 'LOADED 3' in proc.stdout, proc.stderr[-2000:]
    assert 'REGISTERED False False' in proc.stdout  # the import stayed light
    without_plugin = script.replace('import t2r_plugin\n', '')
    if torch_has_safe_globals():
        # the same process without the plugin is refused: the allowlist made the difference
        proc = subprocess.run(
            [sys.executable, '-c', without_plugin], capture_output=True, text=True
        )
        assert proc.returncode != 0 and 'Weights only load failed' in proc.stderr
    else:
        # torch 2.1 loads anything without the plugin; with it, mmengine's loader refuses code
        bad = tmp_path / 'bad.pth'
        torch.save(dict(state_dict=dict(w=torch.zeros(1)), meta=dict(hook=Foreign())), bad)
        proc = subprocess.run(
            [sys.executable, '-c', script.replace(str(tmp_path / 'iter_3.pth'), str(bad))],
            capture_output=True,
            text=True,
        )
        assert proc.returncode != 0 and 'GLOBAL posix.system' in proc.stderr
        assert 'pwned' not in proc.stdout
