"""The hostile-input probe, second round (issue 24): the classes the first round did not cover.

Same machinery and verdicts as :mod:`tests.hardening.test_probe` (its ``Ctx``, ``classify`` and
tally): every case feeds one bad input to a real entry point. Cases whose regression could
crash or exhaust the interpreter (forged info files, huge allocations, signals) run the command
in a subprocess (``Ctx.run_cli``), so a regression kills that process and not pytest. A case
that expects an interruption passes when the command exits 128 + the signal with one
``interrupted`` line and leaves no temporary file.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import List

import numpy as np
import pytest

from .forged_pickles import (
    bytearray_of,
    fanned_references,
    nested_lists,
    object_array_from_bytes,
)
from .probe_framework import (
    CAR,
    Case,
    Ctx,
    Observed,
    edited_infos,
    infer_args,
    judge,
)
from .probe_helpers import metric_samples

REPO = Path(__file__).resolve().parents[2]
CASES: List[Case] = []


def case(surface, name, expect='error', needle='', check=None, slow=False):
    def register(run):
        CASES.append(Case(surface, name, run, expect, needle, check, slow))
        return run

    return register


def run_cli(ctx: Ctx, *args, env=None, timeout=300) -> Observed:
    """``t2r ARGS`` in its own process (a crash or a kill there cannot take pytest with it)."""
    ctx.freeze()
    proc = subprocess.run(
        [sys.executable, '-m', 't2r_plugin.cli', *[str(a) for a in args]],
        capture_output=True,
        text=True,
        cwd=ctx.tmp,
        env=dict(os.environ, PYTHONPATH=str(REPO), **(env or {})),
        timeout=timeout,
    )
    return Observed(rc=proc.returncode, out=proc.stdout, err=proc.stderr)


def hidden_leftovers(folder: Path) -> List[str]:
    """Temporary entries of the atomic writers left in ``folder`` (recursively)."""
    return [str(p) for p in folder.rglob('.*') if '.t2r-' in p.name or '.tmp' in p.name]


def interrupted_cleanly(ctx, obs, signum, folder: Path) -> bool:
    lines = [line for line in obs.err.splitlines() if line.strip() and '%|' not in line]
    return (
        obs.value == 128 + signum
        and lines
        and lines[-1].endswith(f'interrupted ({signal.Signals(signum).name})')
        and sum('interrupted' in line for line in lines) == 1
        and 'Traceback' not in obs.err
        and not hidden_leftovers(folder)
    )


# ============================================================================================
# info files that would corrupt memory or take it (item 1)

IM = 'info memory'


def _stats_on(ctx, data: bytes, name='forged_infos.pkl') -> Observed:
    path = ctx.tmp / name
    path.write_bytes(data)
    return run_cli(ctx, 'stats', '--infos', path)


for name, data, needle in (
    ('object array from raw bytes', object_array_from_bytes(), r"numpy dtype 'O8'"),
    ('object array of a NULL pointer', object_array_from_bytes(b'\0' * 8), r"numpy dtype 'O8'"),
    ('bytearray of 6 GB', bytearray_of(6 * 2**30), r'bytearray\(6442450944\)'),
    ('shared references 2**40', fanned_references(8), 'referents when read'),
    ('nesting 100000 deep', nested_lists(100_000), 'nested deeper than 32'),
):

    def _run(ctx, data=data):
        return _stats_on(ctx, data)

    case(IM, f'stats: {name}', needle=r'forged_infos\.pkl: refused to load: .*' + needle)(_run)

_DATASET_READ = (
    'import sys, copy\n'
    'from mmengine.config import Config\n'
    'from mmengine.registry import init_default_scope\n'
    'from mmdet3d.registry import DATASETS\n'
    'import t2r_plugin.registration\n'
    'init_default_scope("mmdet3d")\n'
    'cfg = Config.fromfile(sys.argv[1]).val_dataloader.dataset\n'
    'cfg.update(ann_file=sys.argv[2], data_root=sys.argv[3])\n'
    'try:\n'
    '    DATASETS.build(cfg)\n'
    'except ValueError as e:\n'
    '    print(e, file=sys.stderr); sys.exit(2)\n'
)


def _dataset_on(ctx, data: bytes) -> Observed:
    """The data loader of ``mim test`` (the dataset) on a forged file, in its own process."""
    path = ctx.tmp / 'forged_infos.pkl'
    path.write_bytes(data)
    config = REPO / 'configs' / '_base_' / 'datasets' / 'talk2radar.py'
    ctx.freeze()
    proc = subprocess.run(
        [sys.executable, '-c', _DATASET_READ, str(config), str(path), str(ctx.root)],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        timeout=300,
    )
    err = proc.stderr.strip().splitlines()[-1:] if proc.returncode == 2 else [proc.stderr]
    return Observed(rc=proc.returncode, err=''.join(f'dataset: error: {e}\n' for e in err))


for name, data, needle in (
    ('dataset: object array from raw bytes', object_array_from_bytes(), r"numpy dtype 'O8'"),
    ('dataset: shared references 2**25', fanned_references(5), 'referents when read'),
):

    def _run(ctx, data=data):
        return _dataset_on(ctx, data)

    case(IM, name, needle=r'forged_infos\.pkl: refused to load: .*' + needle)(_run)


@case(IM, 'deep JSON infos', needle=r'deep\.json: refused to load: .*nested deeper')
def _(ctx):
    path = ctx.tmp / 'deep.json'
    path.write_text('[' * 100_000 + ']' * 100_000)
    return ctx.cli('stats', '--infos', path)


# ============================================================================================
# ids that become file names (item 2)

FN = 'file names'


@pytest.fixture(scope='module')
def talk2car_set(tmp_path_factory):
    from t2r_plugin.datasets.synthetic.talk2car import write_talk2car_set

    return write_talk2car_set(str(tmp_path_factory.mktemp('t2c') / 'nuscenes'), seed=3)


def _talk2car_copy(ctx) -> Path:
    root = ctx.tmp / 'nuscenes'
    shutil.copytree(ctx.talk2car.root, root)
    return root


def _edit_commands(root: Path, split: str, edit) -> Path:
    path = root / 'commands' / f'{split}_commands.json'
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    return path


def _convert_talk2car(ctx, root: Path) -> Observed:
    return ctx.cli(
        'create-data', '--dataset', 'talk2car', '--nuscenes-root', root,
        '--commands', root / 'commands', '--out', ctx.out,
        '--nuscenes-version', ctx.talk2car.version,
    )  # fmt: skip


for name, token in (
    ('absolute command token', '/tmp/t2r-escaped'),
    ('command token leaving the folder', '../../../t2r-escaped'),
    ('command token with a separator', 'a/b'),
):

    def _run(ctx, token=token):
        root = _talk2car_copy(ctx)

        def edit(data):
            data['commands'][0]['command_token'] = token

        _edit_commands(root, 'train', edit)
        ctx.forbidden = [Path('/tmp/t2r-escaped'), ctx.tmp.parent / 't2r-escaped']
        return _convert_talk2car(ctx, root)

    case(FN, name, needle=r'train_commands\.json: commands\[0\]: command_token .* cannot name')(
        _run
    )


@case(FN, 'sample token leaving the folder', needle=r'sample_token .* cannot name a file')
def _(ctx):
    root = _talk2car_copy(ctx)
    _edit_commands(root, 'val', lambda d: d['commands'][0].update(sample_token='../x'))
    return _convert_talk2car(ctx, root)


def _talk2car_infos(ctx, edit) -> str:
    from t2r_plugin.datasets.talk2car_converter import create_talk2car_infos
    from t2r_plugin.io.safe_load import load_info_file

    root = _talk2car_copy(ctx)
    written = create_talk2car_infos(
        str(root), str(root / 'commands'), str(ctx.tmp / 't2c'), ctx.talk2car.version
    )
    data = load_info_file(written['val'])
    edit(data)
    path = ctx.tmp / 'bad_talk2car.pkl'
    path.write_bytes(pickle.dumps(data, protocol=2))
    return str(path)


for key, value in (('prompt_id', '/etc/t2r-x'), ('prompt_id', '../../x'), ('token', '../x')):

    def _run(ctx, key=key, value=value):
        from mmdet3d.registry import DATASETS
        from mmengine.registry import init_default_scope

        import t2r_plugin.registration  # noqa: F401

        ann = _talk2car_infos(ctx, lambda d: d['data_list'][0].update({key: value}))
        init_default_scope('mmdet3d')
        return ctx.api(
            lambda: DATASETS.build(dict(type='Talk2CarDataset', ann_file=ann, test_mode=True))
        )

    case(FN, f'Talk2Car dataset {key} {value}', needle=rf'data_list\[0\]: {key} .* cannot name')(
        _run
    )

for value in ('/tmp/t2r-escaped-picture', '../../t2r-escaped-picture'):

    def _run(ctx, value=value):
        from mmdet3d.structures import Det3DDataSample

        from t2r_plugin.visualization.visualizer import Talk2RadarVisualizer

        out = ctx.tmp / 'work' / 'vis' / 'frame.png'
        out.parent.mkdir(parents=True)
        ctx.forbidden = [Path(value + '.png'), out.parent.parent.parent / 't2r-escaped-picture.png']
        sample = Det3DDataSample(metainfo=dict(prompt_id=value, prompt='the car'))
        vis = Talk2RadarVisualizer(name=f'probe-{abs(hash(value))}-{time.time()}')
        points = np.zeros((4, 7), dtype=np.float32) + 5
        return ctx.api(lambda: vis.add_datasample('x', dict(points=points), sample, out_file=out))

    case(FN, f'visualizer prompt_id {value}', needle='prompt_id .* cannot name a file')(_run)


# ============================================================================================
# outputs: nothing lost (items 3-5)

OU = 'outputs'


def _submission_metric(ctx, folder: Path):
    from t2r_plugin.evaluation.metrics import Talk2RadarMetric

    def run():
        metric = Talk2RadarMetric(ann_file=ctx.ann, format_only=True, submission_dir=str(folder))
        metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
        metric.process({}, metric_samples([0, 1]))
        return metric.compute_metrics(metric.results)

    return run


for name, files in (
    ('format_only into a folder of notes', {'notes.txt': 'mine'}),
    ('format_only into a folder of label-like files', {'00001.txt': 'Car 0 0 0'}),
):

    def _run(ctx, files=files):
        folder = ctx.tmp / 'mine'
        folder.mkdir()
        for fname, text in files.items():
            (folder / fname).write_text(text)
        ctx.protected.append(folder)
        return ctx.api(_submission_metric(ctx, folder))

    case(
        OU, name, needle=r'mine: format_only \(submission_dir\) replaces a submission folder only'
    )(_run)


def _resubmitted(ctx, obs):
    folder = ctx.tmp / 'sub'
    names = sorted(p.name for p in folder.iterdir())
    return obs.value == {'num_samples': 2} and '.t2r-submission' in names and 'old.txt' not in names


@case(OU, 'format_only over an earlier submission', expect='fallback', check=_resubmitted)
def _(ctx):
    folder = ctx.tmp / 'sub'
    _submission_metric(ctx, folder)()
    (folder / 'old.txt').write_text('an earlier run')
    return ctx.api(_submission_metric(ctx, folder))


@case(OU, 'create-data: one of its renames fails', needle='talk2radar_infos_val.pkl')
def _(ctx):
    # the val target is a folder: its rename fails after train and test are renamed in
    ctx.release_only()
    val = ctx.out / 'talk2radar_infos_val.pkl'
    saved = val.read_bytes()
    val.unlink()
    val.mkdir()
    (val / 'keep').write_bytes(saved)
    ctx.protected = [ctx.out]
    return ctx.cli('create-data', '--root', ctx.root, '--out', ctx.out)


def _size_limited(limit: int) -> str:
    """A preexec-like wrapper: run the CLI with files limited to ``limit`` bytes (EFBIG, as a
    full disk fails a write: an OSError without a path)."""
    return (
        'import resource, signal, sys, runpy\n'
        'signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n'
        f'resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n'
        'sys.argv = ["t2r"] + sys.argv[1:]\n'
        'runpy.run_module("t2r_plugin.cli", run_name="__main__")\n'
    )


def run_limited(ctx, limit, *args) -> Observed:
    ctx.freeze()
    proc = subprocess.run(
        [sys.executable, '-c', _size_limited(limit), *[str(a) for a in args]],
        capture_output=True,
        text=True,
        cwd=ctx.tmp,
        env=dict(os.environ, PYTHONPATH=str(REPO), PYTHONWARNINGS='ignore'),  # as in-process
        timeout=600,
    )
    return Observed(rc=proc.returncode, out=proc.stdout, err=proc.stderr)


@case(OU, 'create-data on a full disk', needle=r'talk2radar_infos_\w+\.pkl: File too large')
def _(ctx):
    ctx.release_only()
    ctx.protected = [ctx.out]
    return run_limited(ctx, 512, 'create-data', '--root', ctx.root, '--out', ctx.out)


@case(
    OU,
    'infer --json --show --html on a full disk',
    needle=r'\.(json|html|png): File too large',
    slow=True,
)
def _(ctx):
    outs = [ctx.tmp / 'old.json', ctx.tmp / 'old.png', ctx.tmp / 'old.html']
    for path in outs:
        path.write_text('earlier output')
    ctx.protected = outs
    args = infer_args(
        ctx, '--json', outs[0], '--show', outs[1], '--html', outs[2], '--score-thr', 0.5
    )
    return run_limited(ctx, 20_000, *args)  # the JSON fits, the picture and the page do not


def _cleaned(signum, folder_of):
    def check(ctx, obs):
        return interrupted_cleanly(ctx, obs, signum, folder_of(ctx))

    return check


def _terminal_signals() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_SETMASK, [])


def _interrupt(ctx, args, signum, started) -> Observed:
    """Start ``t2r ARGS``, send ``signum`` once ``started()`` holds, collect the outcome."""
    ctx.freeze()
    proc = subprocess.Popen(
        [sys.executable, '-m', 't2r_plugin.cli', *[str(a) for a in args]],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ctx.tmp,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        # as a command started from a terminal: SIGINT neither ignored nor blocked, whatever
        # the test process inherited or an earlier test left (in full `make test` runs the
        # interrupted synth did not exit within 120 s, while the case alone passes)
        preexec_fn=_terminal_signals,
    )
    deadline = time.monotonic() + 120
    while not started() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=120)
    # not ``rc``: an interrupted command does not exit 0 or 2; the case's check judges it
    return Observed(value=proc.returncode, out=out, err=err)


def _synth_started(ctx):
    return lambda: any('.t2r-' in p.name for p in ctx.tmp.iterdir())


for signum in (signal.SIGTERM, signal.SIGINT):

    def _run(ctx, signum=signum):
        ctx.protected = []
        ctx.forbidden = [ctx.tmp / 'synth']
        return _interrupt(
            ctx,
            ['synth', '--out', ctx.tmp / 'synth', '--frames', 40000],  # not done by the signal
            signum,
            _synth_started(ctx),
        )

    case(
        OU,
        f'{signal.Signals(signum).name} during synth',
        expect='fallback',
        check=_cleaned(signum, lambda ctx: ctx.tmp),
    )(_run)


def _stats_started(ctx):
    import tempfile

    base = Path(tempfile.gettempdir())
    before = {p.name for p in base.glob('t2r-stats-*')}
    ctx.stats_before = before
    return lambda: {p.name for p in base.glob('t2r-stats-*')} - before


def _stats_cleaned(ctx, obs):
    import tempfile

    left = {p.name for p in Path(tempfile.gettempdir()).glob('t2r-stats-*')} - ctx.stats_before
    return interrupted_cleanly(ctx, obs, signal.SIGTERM, ctx.tmp) and not left


@case(OU, 'SIGTERM during stats --root', expect='fallback', check=_stats_cleaned)
def _(ctx):
    ctx.cli('synth', '--out', ctx.tmp / 'big', '--frames', 200)  # long enough to be stopped
    return _interrupt(
        ctx, ['stats', '--root', ctx.tmp / 'big'], signal.SIGTERM, _stats_started(ctx)
    )


def _leftovers_gone(ctx, obs):
    return not hidden_leftovers(ctx.tmp) and (ctx.tmp / 'synth').is_dir()


@case(
    OU, 'the next run removes leftovers of a killed one', expect='fallback', check=_leftovers_gone
)
def _(ctx):
    dead = 2**22 + 12345  # above Linux's default pid_max: no such process
    (ctx.tmp / f'.synth.t2r-{dead}-new-abcd').mkdir()
    (ctx.tmp / f'.synth.t2r-{dead}-new-abcd' / 'x.bin').write_bytes(b'0' * 1000)
    (ctx.tmp / f'.synth.t2r-{dead}-old-efgh').mkdir()
    ctx.protected = []
    return ctx.cli('synth', '--out', ctx.tmp / 'synth', '--frames', 2)


def _link_kept(ctx, obs):
    link = ctx.tmp / 'link'
    return link.is_symlink() and (ctx.tmp / 'real' / 'prompts.jsonl').is_file()


@case(OU, 'synth --overwrite through a symbolic link', expect='fallback', check=_link_kept)
def _(ctx):
    ctx.cli('synth', '--out', ctx.tmp / 'real', '--frames', 2)
    (ctx.tmp / 'link').symlink_to(ctx.tmp / 'real')
    ctx.protected = []
    return ctx.cli('synth', '--out', ctx.tmp / 'link', '--frames', 2, '--overwrite')


# ============================================================================================
# bounded resources (item 6)

RE = 'resources'


def _sparse(path: Path, size: int) -> Path:
    with open(path, 'wb') as f:
        f.truncate(size)
    return path


@case(RE, 'infer --points: a sparse 4 GB file', needle=r'huge\.bin: \d+ points, more than')
def _(ctx):
    return run_cli(ctx, *infer_args(ctx, points=_sparse(ctx.tmp / 'huge.bin', 28 * 2**27)))


@case(RE, 'create-data: a sparse 4 GB point file', needle=r'velodyne/\d+\.bin: \d+ points, more')
def _(ctx):
    ctx.release_only()
    _sparse(ctx.frame('velodyne', '.bin'), 28 * 2**27)
    return run_cli(ctx, 'create-data', '--root', ctx.root, '--out', ctx.out)


@case(
    RE, 'infer --points over a lowered --max-points', needle=r'\.bin: \d+ points, more than the 3'
)
def _(ctx):
    return ctx.cli(*infer_args(ctx, '--max-points', 3))


@case(RE, 'create-data --max-points 0', needle='--max-points must be a positive integer')
def _(ctx):
    return ctx.cli('create-data', '--root', ctx.root, '--out', ctx.out, '--max-points', 0)


@case(RE, 'infer --prompt-batch 0', needle='--prompt-batch must be a positive integer')
def _(ctx):
    return ctx.cli(*infer_args(ctx, '--prompt-batch', 0))


# ============================================================================================
# no silent wrong result (items 7-9)

SI = 'silent'


def _t2c_warned(ctx, obs):
    return 'no commands; the test info file is empty' in obs.out


@case(SI, 'Talk2Car: one empty split', expect='fallback', check=_t2c_warned)
def _(ctx):
    root = _talk2car_copy(ctx)
    _edit_commands(root, 'test', lambda d: d.update(commands=[]))
    ctx.protected = []
    return _convert_talk2car(ctx, root)


@case(SI, 'Talk2Car: every command file empty', needle='no command in any Talk2Car command file')
def _(ctx):
    root = _talk2car_copy(ctx)
    for split in ('train', 'val', 'test'):
        _edit_commands(root, split, lambda d: d.update(commands=[]))
    return _convert_talk2car(ctx, root)


@case(SI, 'Talk2Car: one command in two splits', needle='split leakage: command_token')
def _(ctx):
    root = _talk2car_copy(ctx)
    train = json.loads((root / 'commands' / 'train_commands.json').read_text())
    token = train['commands'][0]['command_token']
    _edit_commands(root, 'test', lambda d: d['commands'][0].update(command_token=token))
    return _convert_talk2car(ctx, root)


for name, text, needle in (
    ('escape character', 'turn \x1b[31mleft', 'U\\+001B'),
    ('bell', 'park\x07 there', 'U\\+0007'),
):

    def _run(ctx, text=text):
        root = _talk2car_copy(ctx)
        _edit_commands(root, 'val', lambda d: d['commands'][0].update(command=text))
        return _convert_talk2car(ctx, root)

    case(SI, f'Talk2Car: {name} in a command', needle='control character ' + needle)(_run)


@case(SI, 'Talk2Car: deep JSON command file', needle=r'val_commands\.json: JSON nested too deeply')
def _(ctx):
    root = _talk2car_copy(ctx)
    (root / 'commands' / 'val_commands.json').write_text('[' * 100_000 + ']' * 100_000)
    return _convert_talk2car(ctx, root)


for name, edit, needle in (
    ('data_list a dict', lambda d: d.update(data_list={}), 'data_list list'),
    ('data_list a string', lambda d: d.update(data_list='abc'), 'data_list list'),
    ('metainfo a list', lambda d: d.update(metainfo=[]), 'metainfo dict'),
    ('prompt a number', lambda d: d['data_list'][0].update(prompt=7), r'prompt 7 is not a text'),
    (
        'tags a string',
        lambda d: d['data_list'][0].update(prompt_tags='motion'),
        'tags must be a list',
    ),
    (
        'NaN box',
        lambda d: d['data_list'][0]['instances'][0].update(bbox_3d=[float('nan')] * 7),
        'holds NaN or inf',
    ),
    (
        'duplicated sample',
        lambda d: d['data_list'].append(dict(d['data_list'][0])),
        'repeats data_list\\[0\\]',
    ),
):

    def _run(ctx, edit=edit):
        def first_with_instances(d):
            d['data_list'].sort(key=lambda s: not s['instances'])
            edit(d)

        ann = edited_infos(ctx, first_with_instances)
        return ctx.cli('stats', '--infos', ann)

    case(SI, f'stats --infos: {name}', needle=r'edited\.pkl: .*' + needle)(_run)


def _saved_config(ctx):
    """The config a training run saves beside its checkpoint (Talk2RadarRunner.dump_config)."""
    from mmengine.config import Config
    from mmengine.registry import RUNNERS

    import t2r_plugin.registration  # noqa: F401
    from t2r_plugin.demo import demo_config

    cfg = demo_config(str(ctx.root), str(ctx.tmp / 'work'), 1, with_text=False)
    runner = RUNNERS.build(cfg)
    runner.dump_config()
    saved = ctx.tmp / 'work' / Path(cfg.filename).name
    return Config.fromfile(str(saved))


def _follows_new_root(ctx, obs):
    from t2r_plugin.engine.runner import apply_data_root

    cfg = obs.value
    if cfg is None:
        return False
    cfg.merge_from_dict(dict(data_root='/new/root'))
    apply_data_root(cfg)
    roots = {cfg[k].dataset.get('data_root') for k in ('train_dataloader', 'val_dataloader')}
    return roots == {'/new/root'} and not cfg.val_evaluator.get('ann_file')


@case(SI, 'saved demo config follows data_root', expect='fallback', check=_follows_new_root)
def _(ctx):
    ctx.protected = []
    return ctx.api(lambda: _saved_config(ctx))


def _runner_with(ctx, key, path):
    from mmengine.registry import RUNNERS

    import t2r_plugin.registration  # noqa: F401
    from t2r_plugin.demo import demo_config

    cfg = demo_config(str(ctx.root), str(ctx.tmp / 'work'), 1, with_text=False)
    if key == 'resume':
        cfg.resume, cfg.load_from = True, path
    else:
        cfg.load_from = path
    runner = RUNNERS.build(cfg)
    runner.load_or_resume()


for key in ('load_from', 'resume'):

    def _run(ctx, key=key):
        path = ctx.checkpoints['truncated']
        return ctx.api(lambda: _runner_with(ctx, key, path))

    case(
        SI,
        f'truncated checkpoint under {key}',
        needle=rf'truncated\.pth \({key}\): truncated or corrupted',
        slow=True,
    )(_run)

for value, needle in ((4096, 'above the 512 positions'), ('thirty', 'must be an integer')):

    def _run(ctx, value=value):
        from mmdet3d.registry import MODELS

        import t2r_plugin.registration  # noqa: F401

        return ctx.api(lambda: MODELS.build(dict(type='HFTextEncoder', max_length=value)))

    case(
        SI, f'text encoder max_length {value!r}', needle='model.text_encoder.max_length .*' + needle
    )(_run)

for name, table in (('sample table a dict', {}), ('scene table a string', 'scenes')):

    def _run(ctx, name=name, table=table):
        root = _talk2car_copy(ctx)
        target = 'sample.json' if name.startswith('sample') else 'scene.json'
        (root / ctx.talk2car.version / target).write_text(json.dumps(table))
        return _convert_talk2car(ctx, root)

    case(SI, f'nuScenes {name}', needle=r'\.json: a nuScenes table is a list of records')(_run)


# ============================================================================================
# the smaller list

SM = 'smaller'


@case(
    SM,
    'infer --labels with an unknown class',
    needle=r"label_2/\d+\.txt: unknown class name 'Spaceship'",
)
def _(ctx):
    labels = ctx.frame('label_2')
    labels.write_text(labels.read_text() + CAR.replace('Car', 'Spaceship') + '\n')
    args = infer_args(
        ctx, '--calib', ctx.frame('calib'), '--labels', labels, '--html', ctx.tmp / 'p.html'
    )
    return ctx.cli(*args)


@case(
    SM, 'prompts.jsonl is a folder', needle=r'prompts\.jsonl: the prompt manifest is not a regular'
)
def _(ctx):
    manifest = ctx.root / 'prompts.jsonl'
    manifest.unlink()
    manifest.mkdir()
    return ctx.cli('create-data', '--root', ctx.root, '--out', ctx.out)


@case(
    SM,
    'prompts.jsonl is a broken link',
    needle=r'prompts\.jsonl: the prompt manifest is not a regular',
)
def _(ctx):
    manifest = ctx.root / 'prompts.jsonl'
    manifest.unlink()
    manifest.symlink_to(ctx.tmp / 'nowhere.jsonl')
    return ctx.cli('create-data', '--root', ctx.root, '--out', ctx.out)


def _empty_labels_warned(ctx, obs):
    return 'no sample has an object' in obs.out


@case(SM, 'VoD labels all empty', expect='fallback', check=_empty_labels_warned)
def _(ctx):
    for path in (ctx.training / 'label_2').iterdir():
        path.write_text('')
    ctx.protected = []
    return ctx.cli('create-data', '--root', ctx.root, '--out', ctx.tmp / 'vod', '--no-prompts')


for k, size in ((5, 4), (8, 8)):

    def _run(ctx, k=k, size=size):
        import torch
        from mmdet3d.registry import MODELS

        import t2r_plugin.registration  # noqa: F401
        from t2r_plugin.models.text_encoders import TextFeatures

        fusion = MODELS.build(dict(type='GatedGraphFusion', in_channels=4, text_channels=6, k=k))
        text = TextFeatures(
            tokens=torch.zeros(1, 3, 6),
            mask=torch.ones(1, 3, dtype=torch.bool),
            pooled=torch.zeros(1, 6),
        )
        return ctx.api(lambda: fusion.fuse(torch.zeros(1, 4, size, size), text))

    case(
        SM,
        f'GGF k={k} on a {size} x {size} map',
        needle=f'k={k} is not smaller than the {size} x {size}',
    )(_run)


# ============================================================================================
# OS errors name the path (item 10)

OS = 'os errors'


@case(OS, 'synth on a full disk', needle=r'synth\S*: ')
def _(ctx):
    ctx.protected = []
    return run_limited(ctx, 4096, 'synth', '--out', ctx.tmp / 'synth', '--frames', 3)


@case(OS, 'eval --json on a full disk', needle=r'out\.json: File too large')
def _(ctx):
    from .probe_framework import label_folders

    gt, pred = label_folders(ctx)
    ctx.protected = [gt, pred]
    return run_limited(ctx, 10, 'eval', '--gt', gt, '--pred', pred, '--json', ctx.tmp / 'out.json')


# ============================================================================================
# the test


def _params():
    return [
        pytest.param(c, id=f'{c.surface}-{c.name}', marks=[pytest.mark.slow] if c.slow else [])
        for c in CASES
    ]


@pytest.mark.parametrize('probe_case', _params())
def test_probe_round2(probe_case, pristine, tmp_path, checkpoints, demo_config, talk2car_set):  # noqa: F811
    ctx = Ctx(tmp_path / 'case', *pristine, checkpoints, demo_config)
    ctx.talk2car = talk2car_set
    judge(probe_case, ctx)
    assert len(CASES) >= 50
