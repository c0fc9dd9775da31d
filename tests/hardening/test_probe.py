"""The hostile-input probe: bad inputs across create-data, synth, eval, infer, the dataset, the
metric and checkpoint loading, each outcome classified.

Every case feeds one bad input to the real entry point (the ``t2r`` command line through
``t2r_plugin.cli.main``, or the Python API) and the outcome is classified as

- **clear error**: exit status 2 with one ``t2r <command>: error:`` line (argparse's usage
  lines and the text model's loading progress bar aside), or in the API one exception of a
  data/value/OS error type on one line, whose text matches what the case expects (the file
  and the problem);
- **documented fallback**: success, and the case's check of the documented behaviour holds
  (e.g. a missing prediction file is evaluated as no detections, with a warning);
- **defect**: anything else, by class: *security* (a payload ran: its marker file exists),
  *data loss* (a protected file or folder changed), *silent wrong result* (success where an
  error was due, or a fallback check that fails), *traceback* (another exception type, a
  traceback, another exit status), *unclear* (the error does not say what the case expects).

A case passes when its class is the one expected (never a defect). The tally is printed at the
end of the session (``tests/hardening/conftest.py``) and written as JSON when
``T2R_PROBE_REPORT`` names a file. Cases that build and run a model are marked ``slow``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path
from typing import List

import numpy as np
import pytest

from tests import REPO

from .probe_framework import (
    CAR,
    Case,
    Ctx,
    Observed,
    _Call,
    append_label,
    build_dataset,
    calib_line,
    edited_infos,
    hostile_infos,
    infer_args,
    judge,
    label_folders,
    run_metric,
    unwritable,
    write_calib_text,
)
from .probe_helpers import lidar_like_points, metric_samples

CASES: List[Case] = []


def case(surface, name, expect='error', needle='', check=None, slow=False):
    def register(run):
        CASES.append(Case(surface, name, run, expect, needle, check, slow))
        return run

    return register


def _params():
    out = []
    for c in CASES:
        marks = [pytest.mark.slow] if c.slow else []
        out.append(pytest.param(c, id=f'{c.surface}-{c.name}', marks=marks))
    return out


# ============================================================================================
# create-data

CD = 'create-data'


def convert(ctx: Ctx, *extra) -> Observed:
    return ctx.cli('create-data', '--root', ctx.root, '--out', ctx.out, *extra)


def _points(ctx):
    return ctx.frame('velodyne', '.bin')


for name, edit, needle in (
    ('truncated points', lambda p: p.write_bytes(p.read_bytes()[:-6]), 'not a multiple of 7'),
    ('empty point file', lambda p: p.write_bytes(b''), 'empty point cloud'),
    (
        'NaN in points',
        lambda p: p.write_bytes(
            np.concatenate([np.fromfile(p, np.float32)[:-1], [np.nan]]).astype(np.float32).tobytes()
        ),
        'NaN or inf',
    ),
    (
        'inf in points',
        lambda p: p.write_bytes(
            np.concatenate([[np.inf], np.fromfile(p, np.float32)[1:]]).astype(np.float32).tobytes()
        ),
        'NaN or inf',
    ),
    (
        'LiDAR file in the radar folder',
        lambda p: lidar_like_points(700).tofile(p),
        'does not read as 7-feature points',
    ),
    (
        'random floats',
        lambda p: np.random.default_rng(0).normal(0, 1e3, 7 * 50).astype(np.float32).tofile(p),
        'does not read as 7-feature points',
    ),
    ('point file is a folder', lambda p: (p.unlink(), p.mkdir()), r'\.bin'),
):

    def _run(ctx, edit=edit):
        ctx.release_only()
        edit(_points(ctx))
        return convert(ctx)

    case(
        CD,
        name,
        needle=r'velodyne/\d+\.bin.*' + needle if name != 'point file is a folder' else needle,
    )(_run)

for name, edit, needle in (
    ('calib without P2', lambda ls: [x for x in ls if not x.startswith('P2:')], 'lacks P2'),
    ('calib repeated key', lambda ls: ls + [x for x in ls if x.startswith('P2:')], 'given twice'),
    ('calib singular Tr', calib_line('Tr_velo_to_cam', ' '.join(['0'] * 12)), 'singular'),
    ('calib singular P2', calib_line('P2', ' '.join(['0'] * 12)), 'singular'),
    ('calib non-numeric', calib_line('R0_rect', 'a b c d e f g h i'), 'non-numeric'),
    ('calib NaN', calib_line('R0_rect', 'nan 0 0 0 1 0 0 0 1'), 'NaN or inf'),
    ('calib wrong count', calib_line('P2', '1 2 3'), 'has 3 values'),
    ('calib garbage line', lambda ls: ls + ['this is not a calibration line'], 'KEY: values'),
):

    def _run(ctx, edit=edit):
        ctx.release_only()
        write_calib_text(ctx.frame('calib'), edit)
        return convert(ctx)

    case(CD, name, needle=r'calib/\d+\.txt.*' + needle)(_run)


for name, line, needle in (
    ('label 14 columns', 'Car 0 0 0 1 2 3 4 1 1 1 1 1 1', 'malformed KITTI label line'),
    ('label non-numeric', CAR.replace('12.0', 'twelve'), 'not a number'),
    ('label zero size', CAR.replace('1.50 1.80 4.00', '0 1.80 4.00'), 'must be > 0'),
    ('label negative size', CAR.replace('1.50 1.80 4.00', '1.50 -1.80 4.00'), 'must be > 0'),
    ('label NaN', CAR.replace('12.0', 'nan'), 'NaN or inf'),
    ('label fractional occlusion', CAR.replace('0.00 0 -1.57', '0.00 1.7 -1.57'), 'integer'),
    ('label unknown class', CAR.replace('Car', 'Spaceship'), 'unknown class name'),
    ('label 17 columns', CAR + ' 0.9 0.1', 'malformed KITTI label line'),
):

    def _run(ctx, line=line):
        ctx.release_only()
        append_label(ctx, line)
        return convert(ctx)

    case(CD, name, needle=r'label_2/\d+\.txt(:\d+)?: .*' + needle)(_run)


@case(CD, 'label not UTF-8', needle=r'label_2/\d+\.txt:\d+: not UTF-8')
def _(ctx):
    ctx.release_only()
    path = ctx.frame('label_2')
    path.write_bytes(path.read_bytes() + b'Caf\xe9 0 0 0 1 2 3 4 1 1 1 1 1 1 0\n')
    return convert(ctx)


for name, data, needle in (
    ('prompt not UTF-8', b'the caf\xe9 car\n', r'prompt/\d+\.txt:1: not UTF-8'),
    ('prompt NUL', b'the\x00car\n', r'prompt/\d+\.txt:1: NUL'),
    ('prompt empty', b'  \n\n', r'prompt/\d+\.txt: empty prompt'),
    ('prompt BOM only', b'\xef\xbb\xbf\n', r'prompt/\d+\.txt: empty prompt'),
):

    def _run(ctx, data=data):
        ctx.release_only()
        ctx.frame('prompt').write_bytes(data)
        return convert(ctx)

    case(CD, name, needle=needle)(_run)


def _bom_stripped(ctx, obs):
    from t2r_plugin.io.safe_load import load_info_file

    prompts = [
        d['prompt'] for d in load_info_file(ctx.out / 'talk2radar_infos_train.pkl')['data_list']
    ]
    return 'the car on the left' in prompts and not any('\ufeff' in p for p in prompts)


@case(CD, 'prompt with a BOM', expect='fallback', check=_bom_stripped)
def _(ctx):
    ctx.release_only()
    ctx.protected = [ctx.training / 'label_2']  # the infos are rewritten
    ctx.frame('prompt').write_bytes(b'\xef\xbb\xbfthe car on the left\n')
    return convert(ctx)


def _manifest(ctx, lines: List[str]) -> Observed:
    path = ctx.tmp / 'manifest.jsonl'
    path.write_text(''.join(line + '\n' for line in lines))
    return convert(ctx, '--manifest', path)


def _first_frame(ctx):
    return ctx.split_ids('train')[0]


for name, make, needle in (
    (
        'manifest invalid JSON',
        lambda f: ['{"frame": "' + f + '", '],
        r'manifest\.jsonl:1: not valid JSON',
    ),
    (
        'manifest not an object',
        lambda f: ['[1, 2, 3]'],
        r'manifest\.jsonl:1: expected a JSON object',
    ),
    (
        'manifest missing key',
        lambda f: [json.dumps(dict(frame=f, prompt='the car'))],
        'missing key',
    ),
    (
        'manifest index out of range',
        lambda f: [json.dumps(dict(frame=f, prompt='the car', objects=[999]))],
        'out of range',
    ),
    (
        'manifest empty prompt',
        lambda f: [json.dumps(dict(frame=f, prompt='   ', objects=[]))],
        r'manifest\.jsonl:1: empty prompt',
    ),
    (
        'manifest unknown tag',
        lambda f: [json.dumps(dict(frame=f, prompt='the car', objects=[], tags=['colour']))],
        'colour',
    ),
    (
        'manifest bad object line',
        lambda f: [json.dumps(dict(frame=f, prompt='the car', objects=['Car 1 2']))],
        'malformed KITTI label line',
    ),
    (
        'manifest NUL prompt',
        lambda f: [json.dumps(dict(frame=f, prompt='the\u0000car', objects=[]))],
        'NUL',
    ),
    (
        'manifest conflicting repeat',
        lambda f: [
            json.dumps(dict(frame=f, prompt='the car', objects=[], tags=['motion'])),
            json.dumps(dict(frame=f, prompt='the car', objects=[], tags=['depth'])),
        ],
        'manifest',
    ),
):

    def _run(ctx, make=make):
        return _manifest(ctx, make(_first_frame(ctx)))

    case(CD, name, needle=needle)(_run)


@case(CD, 'manifest not UTF-8', needle=r'manifest\.jsonl:1: not UTF-8')
def _(ctx):
    path = ctx.tmp / 'manifest.jsonl'
    path.write_bytes(b'{"frame": "00000", "prompt": "caf\xe9", "objects": []}\n')
    return convert(ctx, '--manifest', path)


def _nothing_outside(ctx, obs):
    return not (ctx.tmp.parent / 'escaped').exists() and 'were not used' in obs.out


@case(CD, 'manifest frame id leaving the folder', expect='fallback', check=_nothing_outside)
def _(ctx):
    ctx.protected = [ctx.training / 'label_2']
    lines = (ctx.root / 'prompts.jsonl').read_text().splitlines()
    lines.append(json.dumps(dict(frame='../../escaped', prompt='the car', objects=[])))
    return _manifest(ctx, lines)


def _split_file(ctx, split='train') -> Path:
    return ctx.sensor_dir / 'ImageSets' / f'{split}.txt'


@case(CD, 'split id leaving the folder', needle=r"train\.txt: bad frame id '\.\./x'")
def _(ctx):
    _split_file(ctx).write_text(_split_file(ctx).read_text() + '../x\n')
    return convert(ctx)


@case(CD, 'split leakage train and val', needle='train.*val|val.*train')
def _(ctx):
    _split_file(ctx, 'val').write_text(
        _split_file(ctx, 'val').read_text() + _first_frame(ctx) + '\n'
    )
    return convert(ctx)


@case(CD, 'split not UTF-8', needle=r'train\.txt:\d+: not UTF-8')
def _(ctx):
    _split_file(ctx).write_bytes(_split_file(ctx).read_bytes() + b'\xff\xfe\n')
    return convert(ctx)


def _once_with_warning(ctx, obs):
    from t2r_plugin.io.safe_load import load_info_file

    frames = [
        d['frame_id'] for d in load_info_file(ctx.out / 'talk2radar_infos_train.pkl')['data_list']
    ]
    return 'more than once' in obs.out and len(frames) == len(set(ctx.split_ids('train')))


@case(CD, 'split repeated id', expect='fallback', check=_once_with_warning)
def _(ctx):
    ctx.release_only()
    ctx.protected = [ctx.training / 'label_2']
    _split_file(ctx).write_text(_split_file(ctx).read_text() + _first_frame(ctx) + '\n')
    return convert(ctx)


@case(CD, 'frame without calibration', needle=r'calib/\d+\.txt: calibration file not found')
def _(ctx):
    ctx.release_only()
    ctx.frame('calib').unlink()
    return convert(ctx)


@case(CD, 'frame without label file', needle=r'label_2/\d+\.txt: label file not found')
def _(ctx):
    ctx.release_only()
    ctx.frame('label_2').unlink()
    ctx.protected = [ctx.out]
    return convert(ctx)


def _skipped(ctx, obs):
    return 'skipped 1 frame' in obs.out


@case(CD, 'listed frame absent', expect='fallback', check=_skipped)
def _(ctx):
    ctx.protected = [ctx.training / 'label_2']
    _split_file(ctx).write_text(_split_file(ctx).read_text() + '99999\n')
    return convert(ctx)


@case(CD, 'image is not an image', needle=r'image_2/\d+\.jpg: cannot read image size')
def _(ctx):
    ctx.frame('image_2', '.jpg').write_bytes(b'not a jpeg at all')
    return convert(ctx)


@case(CD, 'out is a file', needle='out_file')
def _(ctx):
    (ctx.tmp / 'out_file').write_text('x')
    return ctx.cli('create-data', '--root', ctx.root, '--out', ctx.tmp / 'out_file')


@case(CD, 'out cannot be written', needle='t2r-probe')
def _(ctx):
    target = unwritable()
    if target is None:
        pytest.skip('no unwritable folder on this machine')
    return ctx.cli('create-data', '--root', ctx.root, '--out', target)


@case(CD, 'root missing', needle='absent_root')
def _(ctx):
    return ctx.cli('create-data', '--root', ctx.tmp / 'absent_root', '--out', ctx.out)


@case(CD, 'sensor folder missing', needle='lidar')
def _(ctx):
    return convert(ctx, '--sensor', 'lidar')


@case(CD, 'manifest path missing', needle='nope.jsonl')
def _(ctx):
    return convert(ctx, '--manifest', ctx.tmp / 'nope.jsonl')


@case(CD, 'unknown format', needle="invalid choice: 'yaml'")
def _(ctx):
    return convert(ctx, '--format', 'yaml')


@case(CD, 'no split files', needle='no split file found')
def _(ctx):
    shutil.rmtree(ctx.sensor_dir / 'ImageSets')
    return convert(ctx)


# ============================================================================================
# synth

SY = 'synth'


for name, options, needle in (
    ('zero frames', ['--frames', '0'], 'num_frames must be >= 1'),
    ('negative frames', ['--frames=-3'], 'num_frames must be >= 1'),
    ('frames not a number', ['--frames', 'ten'], "invalid int value: 'ten'"),
    ('unknown sensor', ['--sensor', 'sonar'], "invalid choice: 'sonar'"),
    ('unknown sensor in a list', ['--sensors', 'radar,foo'], 'sensor folders'),
):

    def _run(ctx, options=options):
        return ctx.cli('synth', '--out', ctx.tmp / 'new', *options)

    case(SY, name, needle=needle)(_run)


@case(SY, 'out is a file', needle='is not a folder')
def _(ctx):
    (ctx.tmp / 'f').write_text('x')
    return ctx.cli('synth', '--out', ctx.tmp / 'f', '--frames', '2')


@case(SY, 'out below a file', needle='f')
def _(ctx):
    (ctx.tmp / 'f').write_text('x')
    ctx.protected.append(ctx.tmp / 'f')
    return ctx.cli('synth', '--out', ctx.tmp / 'f' / 'new', '--frames', '2')


@case(SY, 'out non-empty', needle='folder is not empty.*--overwrite')
def _(ctx):
    ctx.protected.append(ctx.root)
    return ctx.cli('synth', '--out', ctx.root, '--frames', '2')


@case(SY, 'overwrite a folder that is not a dataset', needle='remove it yourself')
def _(ctx):
    ctx.protected.append(ctx.out)
    return ctx.cli('synth', '--out', ctx.out, '--frames', '2', '--overwrite')


def _replaced_whole(ctx, obs):
    names = sorted(os.listdir(ctx.root))
    return 'stray.txt' not in names and json.loads(obs.out)['frames'] == 2


@case(SY, 'overwrite a dataset', expect='fallback', check=_replaced_whole)
def _(ctx):
    ctx.protected = [ctx.out]
    (ctx.root / 'stray.txt').write_text('left from before')
    return ctx.cli('synth', '--out', ctx.root, '--frames', '2', '--overwrite')


@case(SY, 'empty out', needle='empty path')
def _(ctx):
    return ctx.cli('synth', '--out', '', '--frames', '2', '--overwrite')


@case(SY, 'out cannot be written', needle='t2r-probe')
def _(ctx):
    target = unwritable()
    if target is None:
        pytest.skip('no unwritable folder on this machine')
    return ctx.cli('synth', '--out', target, '--frames', '2')


# ============================================================================================
# eval

EV = 'eval'


def evaluate(ctx, gt, pred, *extra) -> Observed:
    ctx.protected += [Path(gt)]
    return ctx.cli('eval', '--gt-labels', gt, '--pred-labels', pred, *extra)


for name, pred_lines, needle in (
    ('pred malformed line', ['Car 1 2'], r'pred/00001\.txt:1: malformed'),
    (
        'pred negative size',
        [CAR.replace('1.50 1.80', '-1.50 1.80') + ' 0.9'],
        r'00001\.txt:1: box size',
    ),
    ('pred zero size', [CAR.replace('1.80 4.00', '1.80 0.00') + ' 0.9'], r'00001\.txt:1: box size'),
    ('pred NaN', [CAR.replace('12.0', 'nan') + ' 0.9'], r'00001\.txt:1: .*NaN or inf'),
    ('pred inf score', [CAR + ' inf'], r'00001\.txt:1: .*NaN or inf'),
    ('pred mixed score columns', [CAR + ' 0.9', CAR], r'00001\.txt:2: prediction file mixes'),
    (
        'pred fractional occlusion',
        [CAR.replace('0.00 0 -1.57', '0.00 0.5 -1.57') + ' 0.9'],
        'integer',
    ),
    ('pred 17 columns', [CAR + ' 0.9 0.8'], 'malformed'),
):

    def _run(ctx, pred_lines=pred_lines):
        gt, pred = label_folders(ctx, pred_lines=pred_lines)
        return evaluate(ctx, gt, pred)

    case(EV, name, needle=needle)(_run)

for name, gt_lines, needle in (
    (
        'gt occlusion 1.5',
        [CAR.replace('0.00 0 -1.57', '0.00 1.5 -1.57')],
        r'gt/00001\.txt:1: .*integer',
    ),
    ('gt NaN', [CAR.replace('1.6 12.0', '1.6 nan')], r'gt/00001\.txt:1: .*NaN'),
    ('gt malformed', ['Car'], r'gt/00001\.txt:1: malformed'),
):

    def _run(ctx, gt_lines=gt_lines):
        gt, pred = label_folders(ctx, gt_lines=gt_lines)
        return evaluate(ctx, gt, pred)

    case(EV, name, needle=needle)(_run)


@case(EV, 'pred not UTF-8', needle=r'pred/00001\.txt:2: not UTF-8')
def _(ctx):
    gt, pred = label_folders(ctx)
    (pred / '00001.txt').write_bytes((CAR + ' 0.9\n').encode() + b'\xff\n')
    return evaluate(ctx, gt, pred)


@case(EV, 'gt not UTF-8', needle=r'gt/00001\.txt:1: not UTF-8')
def _(ctx):
    gt, pred = label_folders(ctx)
    (gt / '00001.txt').write_bytes(b'Caf\xe9 0 0 0 1 2 3 4 1 1 1 1 1 1 0\n')
    return evaluate(ctx, gt, pred)


@case(EV, 'same folder', needle='is the ground-truth folder')
def _(ctx):
    gt, _ = label_folders(ctx)
    return evaluate(ctx, gt, gt)


@case(EV, 'same folder through a link', needle='is the ground-truth folder')
def _(ctx):
    gt, _ = label_folders(ctx)
    (ctx.tmp / 'link').symlink_to(gt)
    return evaluate(ctx, gt, ctx.tmp / 'link')


@case(EV, 'gt folder missing', needle='ground-truth folder .* does not exist')
def _(ctx):
    _, pred = label_folders(ctx)
    return ctx.cli('eval', '--gt-labels', ctx.tmp / 'absent', '--pred-labels', pred)


@case(EV, 'pred folder missing', needle='prediction folder .* does not exist')
def _(ctx):
    gt, _ = label_folders(ctx)
    return evaluate(ctx, gt, ctx.tmp / 'absent')


@case(EV, 'gt folder empty', needle='contains no .txt label files')
def _(ctx):
    _, pred = label_folders(ctx)
    (ctx.tmp / 'empty').mkdir()
    return evaluate(ctx, ctx.tmp / 'empty', pred)


@case(EV, 'gt is a file', needle='does not exist')
def _(ctx):
    _, pred = label_folders(ctx)
    return evaluate(ctx, pred / '00001.txt', pred)


@case(EV, 'prediction without ground truth', needle='have no ground-truth file')
def _(ctx):
    gt, pred = label_folders(ctx)
    (pred / '00002.txt').write_text(CAR + ' 0.9\n')
    return evaluate(ctx, gt, pred)


def _missing_pred_warned(ctx, obs):
    return json.loads((ctx.tmp / 'r.json').read_text())['num_missing_pred_files'] == 1 and any(
        'no prediction file' in w for w in obs.warnings
    )


@case(EV, 'frame without prediction file', expect='fallback', check=_missing_pred_warned)
def _(ctx):
    gt, pred = label_folders(ctx)
    (gt / '00002.txt').write_text(CAR + '\n')
    return evaluate(ctx, gt, pred, '--json', ctx.tmp / 'r.json')


def _unscored(ctx, obs):
    return any('score' in w for w in obs.warnings)


@case(EV, 'predictions without scores', expect='fallback', check=_unscored)
def _(ctx):
    gt, pred = label_folders(ctx, pred_lines=[CAR])
    return evaluate(ctx, gt, pred)


def _blank_ok(ctx, obs):
    return 'Entire annotated area' in obs.out


@case(EV, 'blank lines and a BOM', expect='fallback', check=_blank_ok)
def _(ctx):
    gt, pred = label_folders(ctx)
    (pred / '00001.txt').write_bytes(b'\xef\xbb\xbf' + (CAR + ' 0.9\n\n   \n').encode())
    return evaluate(ctx, gt, pred)


@case(EV, 'empty prediction file', expect='fallback', check=_blank_ok)
def _(ctx):
    gt, pred = label_folders(ctx)
    (pred / '00001.txt').write_text('')
    return evaluate(ctx, gt, pred)


def _unknown_counted(ctx, obs):
    return any('unknown' in w for w in obs.warnings)


@case(EV, 'unknown predicted class', expect='fallback', check=_unknown_counted)
def _(ctx):
    gt, pred = label_folders(ctx, pred_lines=[CAR.replace('Car', 'Bus') + ' 0.9'])
    return evaluate(ctx, gt, pred)


for name, target, needle in (
    ('json folder missing', lambda c: c.tmp / 'absent' / 'r.json', 'does not exist'),
    ('json is a folder', lambda c: c.tmp, 'is a folder'),
    ('json below a file', lambda c: c.tmp / 'gt' / '00001.txt' / 'r.json', 'is not a folder'),
):

    def _run(ctx, target=target):
        gt, pred = label_folders(ctx)
        return evaluate(ctx, gt, pred, '--json', target(ctx))

    case(EV, name, needle=needle)(_run)


@case(EV, 'json cannot be written', needle='t2r-probe')
def _(ctx):
    target = unwritable()
    if target is None:
        pytest.skip('no unwritable folder on this machine')
    gt, pred = label_folders(ctx)
    return evaluate(ctx, gt, pred, '--json', str(target) + '.json')


@case(EV, 'failed evaluation keeps the old json', needle='malformed')
def _(ctx):
    gt, pred = label_folders(ctx, pred_lines=['Car 1'])
    old = ctx.tmp / 'old.json'
    old.write_text('{"kept": true}\n')
    ctx.protected.append(old)
    return evaluate(ctx, gt, pred, '--json', old)


# ============================================================================================
# infer (the command line; cases that run the model are slow)

IN = 'infer'

for value in ('nan', 'inf', '-inf', '-0.5', '1.01'):

    def _run(ctx, value=value):
        return ctx.cli(*infer_args(ctx, f'--score-thr={value}'))

    case(IN, f'score threshold {value}', needle=r'score threshold must be a number in \[0, 1\]')(
        _run
    )

for name, prompt, needle in (
    ('empty prompt', '', 'prompt #0 is empty'),
    ('blank prompt', ' \t ', 'prompt #0 is empty'),
    ('NUL in prompt', 'the\x00car', 'U\\+0000'),
    ('escape character in prompt', 'the \x1b[31mcar', 'U\\+001B'),
    ('undecodable prompt bytes', 'caf\udce9 car', 'not valid UTF-8'),
    ('bell in prompt', 'car\x07', 'U\\+0007'),
):

    def _run(ctx, prompt=prompt):
        return ctx.cli(*infer_args(ctx, prompt=prompt))

    case(IN, name, needle=needle)(_run)


def _bad_points(ctx, name, data: bytes) -> Path:
    path = ctx.tmp / name
    path.write_bytes(data)
    return path


for name, make, needle in (
    ('points missing', lambda c: c.tmp / 'absent.bin', 'point file not found'),
    ('points truncated', lambda c: _bad_points(c, 'p.bin', b'\0' * 30), 'not a multiple of 7'),
    ('points empty', lambda c: _bad_points(c, 'p.bin', b''), 'empty point cloud'),
    (
        'points NaN',
        lambda c: _bad_points(c, 'p.bin', np.full((3, 7), np.nan, np.float32).tobytes()),
        'NaN or inf',
    ),
    (
        'points from a LiDAR',
        lambda c: _bad_points(c, 'lidar.bin', lidar_like_points(700).tobytes()),
        'does not read as 7-feature points',
    ),
    (
        'points random bytes',
        lambda c: _bad_points(c, 'r.bin', np.random.default_rng(1).bytes(28 * 40)),
        r'r\.bin',
    ),
    ('points a folder', lambda c: c.tmp, 'point file not found'),
):

    def _run(ctx, make=make):
        return ctx.cli(*infer_args(ctx, points=make(ctx)))

    case(IN, name, needle=needle)(_run)  # checked before the model is built

for name, make, needle in (
    ('calib missing', lambda c: c.tmp / 'absent.txt', 'calib.* not found|absent.txt'),
    (
        'calib singular',
        lambda c: (
            write_calib_text(c.frame('calib'), calib_line('Tr_velo_to_cam', ' '.join(['0'] * 12))),
            c.frame('calib'),
        )[1],
        'singular',
    ),
    (
        'calib repeated key',
        lambda c: (
            write_calib_text(c.frame('calib'), lambda ls: ls + [ls[2]]),
            c.frame('calib'),
        )[1],
        'given twice',
    ),
):

    def _run(ctx, make=make):
        return ctx.cli(*infer_args(ctx, '--calib', make(ctx)))

    case(IN, name, needle=needle)(_run)


def _config(ctx, name, text) -> Path:
    path = ctx.tmp / name
    path.write_text(text)
    return path


for name, make, needle in (
    ('config is a checkpoint', lambda c: c.checkpoints['full'], 'not a config file'),
    ('config syntax error', lambda c: _config(c, 's.py', 'model = dict(\n'), 'syntax error'),
    (
        'config unknown type',
        lambda c: _config(c, 'u.py', "model = dict(type='NoSuchModel')\n"),
        'cannot build its model',
    ),
    ('config missing', lambda c: c.tmp / 'absent.py', 'config file not found'),
    ('config is a folder', lambda c: c.tmp, 'config file not found'),
    (
        'config raises',
        lambda c: _config(c, 'r.py', 'x = 1 / 0\n'),
        'cannot load the config.*division',
    ),
):

    def _run(ctx, make=make):
        args = infer_args(ctx)
        args[1] = make(ctx)
        return ctx.cli(*args)

    case(IN, name, needle=needle)(_run)

for name, needle in (
    ('random', 'not a PyTorch checkpoint'),
    ('truncated', 'truncated or corrupted'),
    ('empty_file', 'empty or truncated'),
    ('raw_pickle', 'not a PyTorch checkpoint'),
    ('refused', 'refused: it asks for the pickled global'),
    ('empty', 'empty state_dict'),
    ('text_blind', 'does not fit the model: .* text_fusion'),
):

    def _run(ctx, name=name):
        ctx.marker = Path(ctx.checkpoints['marker'])
        return ctx.cli(*infer_args(ctx, checkpoint=name))

    case(IN, f'checkpoint {name}', needle=needle, slow=name == 'text_blind')(_run)


@case(IN, 'checkpoint missing', needle='checkpoint not found')
def _(ctx):
    return ctx.cli(*infer_args(ctx, checkpoint=str(ctx.tmp / 'absent.pth')))


@case(IN, 'checkpoint is a folder', needle='checkpoint not found')
def _(ctx):
    return ctx.cli(*infer_args(ctx, checkpoint=str(ctx.tmp)))


@case(IN, 'empty state_dict with --allow-partial', needle='empty state_dict')
def _(ctx):
    return ctx.cli(*infer_args(ctx, '--allow-partial', checkpoint='empty'))


def _partial_warned(ctx, obs):
    return any('does not fit the model' in w for w in obs.warnings) and 'boxes' in obs.out


@case(
    IN, 'text-blind checkpoint with --allow-partial', 'fallback', check=_partial_warned, slow=True
)
def _(ctx):
    return ctx.cli(*infer_args(ctx, '--allow-partial', checkpoint='text_blind'))


for device, needle in (
    ('gpu7', 'not a torch device name'),
    ('cpu:x', 'not a torch device name'),
    ('cuda:0', 'not available|has \\d+ cuda'),
    ('cuda:99', 'not available|has \\d+ cuda'),
    ('', 'not a torch device name'),
):

    def _run(ctx, device=device):
        import torch

        if device == 'cuda:0' and torch.cuda.is_available():
            pytest.skip('this machine has CUDA')
        return ctx.cli(*infer_args(ctx, '--device', device))

    case(IN, f'device {device or "empty"}', needle=needle)(_run)

for name, option, target, needle in (
    ('json folder missing', '--json', lambda c: c.tmp / 'absent' / 'r.json', 'does not exist'),
    ('json is a folder', '--json', lambda c: c.tmp, 'is a folder'),
    ('show not a png', '--show', lambda c: c.tmp / 'pic.jpg', 'PNG'),
    ('show folder missing', '--show', lambda c: c.tmp / 'absent' / 'pic', 'does not exist'),
):

    def _run(ctx, option=option, target=target):
        return ctx.cli(*infer_args(ctx, option, target(ctx)))

    case(IN, name, needle=needle)(_run)


def _picture(ctx, obs):
    return f'picture: {ctx.tmp / "pic.png"}' in obs.out and (ctx.tmp / 'pic.png').is_file()


@case(IN, 'show without an extension', expect='fallback', check=_picture, slow=True)
def _(ctx):
    return ctx.cli(*infer_args(ctx, '--show', ctx.tmp / 'pic'))


def _empty_warned(ctx, obs):
    return '0 boxes' in obs.out and any('point range' in w for w in obs.warnings)


@case(IN, 'no point in range', expect='fallback', check=_empty_warned, slow=True)
def _(ctx):
    behind = np.zeros((40, 7), np.float32)
    behind[:, 0] = -30.0
    return ctx.cli(*infer_args(ctx, points=_bad_points(ctx, 'behind.bin', behind.tobytes())))


def _normalised(text):
    return lambda ctx, obs: f"'{text}': " in obs.out


@case(IN, 'prompt with a BOM', 'fallback', check=_normalised('the car on the left'), slow=True)
def _(ctx):
    return ctx.cli(*infer_args(ctx, prompt='\ufeffthe car on the left'))


def _warned(word):
    return lambda ctx, obs: any(word in w for w in obs.warnings) and 'boxes' in obs.out


@case(IN, 'non-ASCII prompt', 'fallback', check=_warned('non-ASCII'), slow=True)
def _(ctx):
    return ctx.cli(*infer_args(ctx, prompt='the car on the \u5de6'))


@case(IN, 'over-long prompt', 'fallback', check=_warned('truncated'), slow=True)
def _(ctx):
    return ctx.cli(*infer_args(ctx, prompt=' '.join(['the red car on the left'] * 12)))


@case(IN, 'undecodable argv bytes (real process)', needle='not valid UTF-8', slow=True)
def _(ctx):
    ctx.freeze()
    args = [os.fsencode(str(a)) for a in infer_args(ctx, prompt='x')]
    args[-1] = b'caf\xe9 car'
    proc = subprocess.run(
        [os.fsencode(str(REPO / '.venv' / 'bin' / 't2r')), *args],
        capture_output=True,
        timeout=600,
        env=dict(os.environ, PYTHONIOENCODING='utf-8'),
    )
    return Observed(rc=proc.returncode, out=proc.stdout.decode(), err=proc.stderr.decode())


# ============================================================================================
# the dataset

DS = 'dataset'

for name, payload in (
    ('pickle os.system', lambda m: _Call(os.system, f'touch {m}')),
    ('pickle exec', lambda m: _Call(exec, f'open({str(m)!r}, "w").close()')),
    ('pickle subprocess', lambda m: _Call(subprocess.call, ['touch', str(m)])),
    (
        'pickle in a numpy object array',
        lambda m: np.array([_Call(os.system, f'touch {m}')], dtype=object),
    ),
    ('pickle shutil.rmtree', lambda m: _Call(shutil.rmtree, '/nonexistent-t2r')),
):

    def _run(ctx, payload=payload):
        ann = hostile_infos(ctx, payload(ctx.marker))
        return ctx.api(lambda: build_dataset(ctx, ann))

    case(DS, name, needle=r'hostile_infos\.pkl: refused to load')(_run)


@case(DS, 'pickle read for data_root', needle=r'hostile_infos\.pkl: refused to load')
def _(ctx):
    ann = hostile_infos(ctx, _Call(os.system, f'touch {ctx.marker}'))
    return ctx.api(lambda: build_dataset(ctx, ann, data_root=None))


for name, edit, needle in (
    ('infos a list', lambda d: [d], 'not a Talk2Radar info file'),
    (
        'infos without metainfo',
        lambda d: dict(data_list=d['data_list']),
        'not a Talk2Radar info file',
    ),
    ('infos of another dataset', lambda d: d['metainfo'].update(dataset='VoD'), "'VoD'"),
    ('sample not a dict', lambda d: d['data_list'].insert(0, 'x'), r'data_list\[0\] is a str'),
    (
        'sample missing keys',
        lambda d: d['data_list'][0].pop('prompt'),
        r'data_list\[0\] lacks prompt',
    ),
    (
        'frame_id leaving the folder',
        lambda d: d['data_list'][0].update(frame_id='../../x'),
        'frame_id',
    ),
    ('prompt_id with a slash', lambda d: d['data_list'][0].update(prompt_id='a/b'), 'prompt_id'),
    (
        'prompt_id absolute',
        lambda d: d['data_list'][0].update(prompt_id='/etc/passwd'),
        'prompt_id',
    ),
    ('sample_idx negative', lambda d: d['data_list'][0].update(sample_idx=-4), 'sample_idx'),
    ('sample_idx a path', lambda d: d['data_list'][0].update(sample_idx='../3'), 'sample_idx'),
    ('frame_id a float', lambda d: d['data_list'][0].update(frame_id=1.5), 'frame_id 1.5'),
):

    def _run(ctx, edit=edit):
        ann = edited_infos(ctx, edit)
        return ctx.api(lambda: build_dataset(ctx, ann))

    case(DS, name, needle=needle)(_run)


@case(DS, 'no data_root anywhere', needle='no data_root')
def _(ctx):
    ann = edited_infos(ctx, lambda d: d['metainfo'].pop('data_root'))
    return ctx.api(lambda: build_dataset(ctx, ann, data_root=None))


@case(DS, 'training on the label-less test split', needle='has no labels')
def _(ctx):
    ann = str(ctx.out / 'talk2radar_infos_test.pkl')
    return ctx.api(lambda: build_dataset(ctx, ann, test_mode=False))


for name, data, needle in (
    ('info file empty', b'', 'not a readable info pickle'),
    ('info file random bytes', np.random.default_rng(2).bytes(200), 'not a readable|refused'),
    ('info file truncated', None, 'not a readable info pickle'),
):

    def _run(ctx, data=data):
        path = ctx.tmp / 'broken.pkl'
        path.write_bytes(data if data is not None else Path(ctx.ann).read_bytes()[:300])
        return ctx.api(lambda: build_dataset(ctx, str(path)))

    case(DS, name, needle=needle)(_run)


@case(DS, 'info file yaml', needle=r'\.yaml: info files are \.pkl or \.json')
def _(ctx):
    path = ctx.tmp / 'infos.yaml'
    path.write_text('metainfo: {}\n')
    return ctx.api(lambda: build_dataset(ctx, str(path)))


@case(DS, 'info file broken JSON', needle=r'broken\.json:1: not valid JSON')
def _(ctx):
    path = ctx.tmp / 'broken.json'
    path.write_text('{"metainfo": ')
    return ctx.api(lambda: build_dataset(ctx, str(path)))


@case(DS, 'info file missing', needle='info file not found')
def _(ctx):
    return ctx.api(lambda: build_dataset(ctx, str(ctx.tmp / 'absent.pkl')))


@case(DS, 'point file gone', needle='point file not found')
def _(ctx):
    for bin_file in (ctx.training / 'velodyne').iterdir():
        bin_file.unlink()
    return ctx.api(lambda: build_dataset(ctx, ctx.ann, index=0))


@case(DS, 'point file replaced by a LiDAR file', needle='does not read as 7-feature points')
def _(ctx):
    for bin_file in (ctx.training / 'velodyne').iterdir():
        lidar_like_points(700).tofile(bin_file)
    return ctx.api(lambda: build_dataset(ctx, ctx.ann, index=0))


def _json_reads(ctx, obs):
    return len(obs.value) > 0


@case(DS, 'JSON infos', expect='fallback', check=_json_reads)
def _(ctx):
    from t2r_plugin.io.safe_load import load_info_file

    path = ctx.tmp / 'infos.json'
    path.write_text(json.dumps(load_info_file(ctx.ann)))
    return ctx.api(lambda: build_dataset(ctx, str(path), data_root=None))


@case(DS, 'numpy arrays in infos', expect='fallback', check=_json_reads)
def _(ctx):
    def edit(d):
        cam = d['data_list'][0]['images']['CAM2']
        cam['lidar2cam'] = np.asarray(cam['lidar2cam'])

    return ctx.api(lambda: build_dataset(ctx, edited_infos(ctx, edit)))


# ============================================================================================
# the metric

ME = 'metric'

for name, payload in (
    ('pickle os.system', lambda m: _Call(os.system, f'touch {m}')),
    ('pickle eval', lambda m: _Call(eval, f'open({str(m)!r}, "w")')),
    ('pickle builtins.open', lambda m: _Call(open, str(m), 'w')),
):

    def _run(ctx, payload=payload):
        ann = hostile_infos(ctx, payload(ctx.marker))
        return ctx.api(lambda: run_metric(ctx, ann))

    case(ME, name, needle=r'hostile_infos\.pkl: refused to load')(_run)


for name, folder, needle in (
    ('pred_label_dir is label_2', lambda c: dict(pred_label_dir=c.training / 'label_2'), 'is'),
    (
        'pred_label_dir inside label_2',
        lambda c: dict(pred_label_dir=c.training / 'label_2' / 'p'),
        'is inside',
    ),
    ('pred_label_dir contains label_2', lambda c: dict(pred_label_dir=c.training), 'contains'),
    ('pred_label_dir is the dataset root', lambda c: dict(pred_label_dir=c.root), 'contains'),
    ('gt_label_dir is label_2', lambda c: dict(gt_label_dir=c.training / 'label_2'), 'is'),
    (
        'submission_dir is label_2',
        lambda c: dict(format_only=True, submission_dir=c.training / 'label_2'),
        'is',
    ),
    ('pred_label_dir links to label_2', lambda c: dict(pred_label_dir=_link(c)), 'is'),
):

    def _run(ctx, folder=folder):
        return ctx.api(
            lambda: run_metric(
                ctx, **{k: str(v) if isinstance(v, Path) else v for k, v in folder(ctx).items()}
            )
        )

    case(ME, name, needle=needle + ' the ground-truth folder')(_run)


def _link(ctx):
    link = ctx.tmp / 'link'
    link.symlink_to(ctx.training / 'label_2')
    return link


@case(ME, 'pred and gt in one folder', needle='pred_label_dir .* is gt_label_dir')
def _(ctx):
    shared = str(ctx.tmp / 'shared')
    return ctx.api(lambda: run_metric(ctx, pred_label_dir=shared, gt_label_dir=shared))


@case(ME, 'pred_label_dir is a file', needle='exists and is not a folder')
def _(ctx):
    (ctx.tmp / 'f').write_text('x')
    return ctx.api(lambda: run_metric(ctx, pred_label_dir=str(ctx.tmp / 'f')))


@case(ME, 'pred_label_dir cannot be written', needle='t2r-probe')
def _(ctx):
    target = unwritable()
    if target is None:
        pytest.skip('no unwritable folder on this machine')
    return ctx.api(lambda: run_metric(ctx, pred_label_dir=str(target)))


for name, edit, mode, needle in (
    (
        'prompt_id leaving the folder',
        lambda d: d['data_list'][0].update(prompt_id='../../escaped_0'),
        'prompt_id',
        'escaped_0',
    ),
    (
        'frame_id leaving the folder',
        lambda d: d['data_list'][0].update(frame_id='../x'),
        'frame_id',
        r"frame_id '\.\./x'",
    ),
    (
        'prompt_id with a NUL',
        lambda d: d['data_list'][0].update(prompt_id='a\x00b'),
        'prompt_id',
        'cannot name a file',
    ),
    (
        'repeated prompt ids',
        lambda d: d['data_list'][1].update(prompt_id=d['data_list'][0]['prompt_id']),
        'prompt_id',
        'repeated',
    ),
):

    def _run(ctx, edit=edit, mode=mode):
        ann = edited_infos(ctx, edit)
        out = ctx.tmp / 'pred'
        ctx.forbidden += [ctx.tmp.parent / 'escaped_0.txt', ctx.tmp / 'x.txt']
        return ctx.api(lambda: run_metric(ctx, ann, pred_label_dir=str(out), label_file_names=mode))

    case(ME, name, needle=needle)(_run)


for name, edit, needle in (
    (
        'sample_idx twice',
        lambda d: d['data_list'][1].update(sample_idx=d['data_list'][0]['sample_idx']),
        'occurs twice',
    ),
    ('sample_idx not a number', lambda d: d['data_list'][0].update(sample_idx='x1'), 'sample_idx'),
    (
        'sample without sample_idx',
        lambda d: d['data_list'][0].pop('sample_idx'),
        'has no sample_idx',
    ),
    (
        'lidar2cam misshapen',
        lambda d: d['data_list'][0]['images']['CAM2'].update(lidar2cam=[[1, 0], [0, 1]]),
        'lidar2cam has shape',
    ),
    ('camera missing', lambda d: d['data_list'][0].update(images={}), 'images.CAM2 needs'),
    ('infos of another dataset', lambda d: d['metainfo'].update(dataset='VoD'), "'VoD'"),
):

    def _run(ctx, edit=edit):
        ann = edited_infos(ctx, edit)
        return ctx.api(lambda: run_metric(ctx, ann))

    case(ME, name, needle=needle)(_run)


@case(ME, 'predictions for an unknown sample', needle='sample_idx 999')
def _(ctx):
    return ctx.api(lambda: run_metric(ctx, indices=(0, 999)))


@case(ME, 'a sample predicted twice', needle='predicted twice')
def _(ctx):
    return ctx.api(lambda: run_metric(ctx, indices=(0, 0)))


@case(ME, 'info file missing', needle='absent.pkl')
def _(ctx):
    return ctx.api(lambda: run_metric(ctx, str(ctx.tmp / 'absent.pkl')))


@case(ME, 'NaN predicted box', needle='NaN/inf')
def _(ctx):
    import torch
    from mmdet3d.structures import LiDARInstance3DBoxes

    from t2r_plugin.evaluation.metrics import Talk2RadarMetric

    def run():
        metric = Talk2RadarMetric(ann_file=ctx.ann)
        metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
        sample = metric_samples([0])[0]
        sample['pred_instances_3d']['bboxes_3d'] = LiDARInstance3DBoxes(
            torch.tensor([[math.nan, 0, 0, 4, 2, 1.5, 0]])
        )
        metric.process({}, [sample])

    return ctx.api(run)


def _degenerate_dropped(ctx, obs):
    return any('dropped 1 of 1 predicted boxes' in w for w in obs.warnings)


@case(ME, 'negative predicted size', expect='fallback', check=_degenerate_dropped)
def _(ctx):
    import torch
    from mmdet3d.structures import LiDARInstance3DBoxes

    from t2r_plugin.evaluation.metrics import Talk2RadarMetric

    def run():
        metric = Talk2RadarMetric(ann_file=ctx.ann)
        metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
        sample = metric_samples([0])[0]
        sample['pred_instances_3d']['bboxes_3d'] = LiDARInstance3DBoxes(
            torch.tensor([[12.0, 0, -1, -4, 1.8, 1.6, 0]])
        )
        metric.process({}, [sample])
        return metric.compute_metrics(metric.results)

    return ctx.api(run)


@case(ME, 'predicted label out of range', needle='out of range')
def _(ctx):
    from t2r_plugin.evaluation.metrics import Talk2RadarMetric

    def run():
        metric = Talk2RadarMetric(ann_file=ctx.ann)
        metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
        sample = metric_samples([0])[0]
        sample['pred_instances_3d']['labels_3d'][:] = 7
        metric.process({}, [sample])

    return ctx.api(run)


def _labels_written(ctx, obs):
    return len(os.listdir(ctx.tmp / 'pred')) == 2 and isinstance(obs.value, dict)


@case(ME, 'JSON infos with label files', expect='fallback', check=_labels_written)
def _(ctx):
    from t2r_plugin.io.safe_load import load_info_file

    path = ctx.tmp / 'infos.json'
    path.write_text(json.dumps(load_info_file(ctx.ann)))
    return ctx.api(lambda: run_metric(ctx, str(path), pred_label_dir=str(ctx.tmp / 'pred')))


# ============================================================================================
# checkpoint loading (the API)

CK = 'checkpoint'


def _load(ctx, name, allow_partial=False, model=None):
    from t2r_plugin.apis.checkpoint import load_weights

    path = ctx.checkpoints.get(name, name)
    return load_weights(model or _tiny_model(), str(path), allow_partial=allow_partial)


def _tiny_model():
    import torch

    torch.manual_seed(0)
    return torch.nn.Sequential(
        torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4), torch.nn.Linear(4, 2)
    )


def _save(ctx, name, obj, legacy=False) -> str:
    import torch

    path = ctx.tmp / f'{name}.pth'
    torch.save(obj, path, _use_new_zipfile_serialization=not legacy)
    return str(path)


for name, needle in (
    ('random', 'not a PyTorch checkpoint'),
    ('truncated', 'truncated or corrupted'),
    ('empty_file', 'empty or truncated'),
    ('raw_pickle', 'not a PyTorch checkpoint'),
    ('refused', 'refused'),
    ('empty', '.*empty state_dict'),
):

    def _run(ctx, name=name):
        ctx.marker = Path(ctx.checkpoints['marker'])
        return ctx.api(lambda: _load(ctx, name))

    case(CK, name, needle=rf'{name}\.pth: {needle}')(_run)


@case(CK, 'refused payload in a legacy file', needle='refused')
def _(ctx):
    path = _save(
        ctx,
        'legacy_evil',
        dict(state_dict=dict(x=_Call(os.system, f'touch {ctx.marker}'))),
        legacy=True,
    )
    return ctx.api(lambda: _load(ctx, path))


@case(CK, 'refused eval payload', needle='refused')
def _(ctx):
    path = _save(
        ctx, 'evil', dict(state_dict=dict(x=_Call(eval, f'open({str(ctx.marker)!r}, "w")')))
    )
    return ctx.api(lambda: _load(ctx, path))


@case(CK, 'not a dict', needle='holds a list')
def _(ctx):
    return ctx.api(lambda: _load(ctx, _save(ctx, 'list', [1, 2, 3])))


@case(CK, 'a value that is not a tensor', needle="entry '0.weight' is a str")
def _(ctx):
    state = dict(_tiny_model().state_dict())
    state['0.weight'] = 'weights'
    return ctx.api(lambda: _load(ctx, _save(ctx, 'str', dict(state_dict=state))))


@case(CK, 'reshaped tensor', needle=r'1 with another shape .*0\.weight')
def _(ctx):
    import torch

    state = dict(_tiny_model().state_dict())
    state['0.weight'] = torch.zeros(4, 5)
    return ctx.api(lambda: _load(ctx, _save(ctx, 'shape', dict(state_dict=state))))


@case(CK, 'missing tensors', needle=r'2 of \d+ model tensors missing .*\(2: 2')
def _(ctx):
    state = {k: v for k, v in _tiny_model().state_dict().items() if not k.startswith('2.')}
    return ctx.api(lambda: _load(ctx, _save(ctx, 'missing', dict(state_dict=state))))


@case(CK, 'unexpected tensors', needle=r'1 checkpoint tensors the model does not have')
def _(ctx):
    import torch

    state = dict(_tiny_model().state_dict())
    state['head.weight'] = torch.zeros(2)
    return ctx.api(lambda: _load(ctx, _save(ctx, 'extra', dict(state_dict=state))))


def _loaded(ctx, obs):
    return obs.value is not None and obs.value.fits


@case(CK, 'DDP module prefix', expect='fallback', check=_loaded)
def _(ctx):
    state = {f'module.{k}': v for k, v in _tiny_model().state_dict().items()}
    return ctx.api(lambda: _load(ctx, _save(ctx, 'ddp', dict(state_dict=state))))


@case(CK, 'bare state_dict', expect='fallback', check=_loaded)
def _(ctx):
    return ctx.api(lambda: _load(ctx, _save(ctx, 'bare', _tiny_model().state_dict())))


@case(CK, 'legacy file format', expect='fallback', check=_loaded)
def _(ctx):
    return ctx.api(
        lambda: _load(
            ctx, _save(ctx, 'legacy', dict(state_dict=_tiny_model().state_dict()), legacy=True)
        )
    )


def _partial(ctx, obs):
    return (
        obs.value is not None
        and obs.value.missing
        and any('does not fit' in w for w in obs.warnings)
    )


@case(CK, 'missing tensors with allow_partial', expect='fallback', check=_partial)
def _(ctx):
    state = {k: v for k, v in _tiny_model().state_dict().items() if not k.startswith('2.')}
    return ctx.api(
        lambda: _load(ctx, _save(ctx, 'missing', dict(state_dict=state)), allow_partial=True)
    )


@case(CK, 'nothing fits with allow_partial', needle='no tensor of it fits')
def _(ctx):
    import torch

    return ctx.api(
        lambda: _load(
            ctx, _save(ctx, 'foreign', dict(state_dict=dict(x=torch.zeros(1)))), allow_partial=True
        )
    )


@case(CK, 'mmengine runner checkpoint with numpy meta', expect='fallback', check=_loaded)
def _(ctx):
    from mmengine.runner.checkpoint import save_checkpoint

    path = str(ctx.tmp / 'runner.pth')
    meta = dict(epoch=np.int64(3), iter=np.int64(30), lr=np.float64(1e-3), hist=np.arange(3))
    save_checkpoint(dict(meta=meta, state_dict=_tiny_model().state_dict()), path)
    return ctx.api(lambda: _load(ctx, path))


# ============================================================================================
# the test


@pytest.mark.parametrize('probe_case', _params())
def test_probe(probe_case: Case, pristine, tmp_path, checkpoints, demo_config):
    ctx = Ctx(tmp_path / 'case', *pristine, checkpoints, demo_config)
    judge(probe_case, ctx)
    assert len(CASES) >= 150
