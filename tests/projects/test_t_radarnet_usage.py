"""The commands of projects/T-RadarNet/README.md's usage section, run as written, with the
paper's Radar5 config on the release layout.

The shell block is read from the README and run line by line with bash, from a folder that
holds the repository's ``projects/`` and ``configs/`` (links) and, at ``ROOT``, a synthetic
Talk2Radar set written by ``t2r synth`` with only what the release ships (its ``prompt/``
folders: the multi-prompt manifest is removed, one prompt per frame). Three things differ from a
real run, each stated here: ``--cfg-options`` of the train, test and infer lines get the text
model as a local tiny ALBERT (the paper's encoder family; ``albert/albert-base-v2`` cannot be
downloaded here, nothing else of the model changes: the paper's 320 x 320 grid), the train
line also ``train_cfg.max_epochs=1 train_dataloader.dataset.indices=2`` (one epoch of one
iteration instead of 80 epochs), and the checkpoint is then ``epoch_1.pth``. The plugin comes
from the installed package only (nothing of the tests is on the path), as for a user. The
submission config (``-radar5-test.py``) is then run on the same checkpoint.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import subprocess
from pathlib import Path

import pytest

from t2r_plugin.evaluation.metrics.base_vod_metric import SUBMISSION_MARKER
from t2r_plugin.testing import text_model_options
from tests import REPO
from tests.training.train_setup import run_command, subprocess_env, tail, venv_bin

pytestmark = pytest.mark.slow

README = REPO / 'projects' / 'T-RadarNet' / 'README.md'
PAPER = 't-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py'
SUBMISSION = PAPER.replace('-radar5.py', '-radar5-test.py')
OFFLINE = 't-radarnet_pillar016_second_dfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py'
SENSOR = 'radar_5frames'
WORK = 'work_dirs/t-radarnet'
TIMEOUT_S = 900


def usage_lines() -> list:
    """The lines of the first shell block of the usage section."""
    text = README.read_text()
    section = text[text.index('## Usage') : text.index('## Differences from the paper')]
    block = section.split('```shell\n', 1)[1].split('```', 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def as_run_here(line: str, root: Path, text_model: Path) -> str:
    """The README line with the three stated differences and ``ROOT`` set."""
    line = line.replace('epoch_80.pth', 'epoch_1.pth')
    if line.startswith(('mim train ', 'mim test ', 't2r infer ')):
        if '--cfg-options' not in line:
            line += ' --cfg-options'
        line += ' ' + ' '.join(text_model_options(text_model))
    if line.startswith('mim train '):
        line += ' train_cfg.max_epochs=1 train_dataloader.dataset.indices=2'
    return re.sub(r'\bROOT\b', str(root), line)


@pytest.fixture(scope='module')
def usage_run(tmp_path_factory, tiny_albert):
    here = tmp_path_factory.mktemp('usage')
    for name in ('projects', 'configs'):
        (here / name).symlink_to(REPO / name)
    root = here / 'talk2radar'
    env = subprocess_env(threads=1)
    env.pop('PYTHONPATH')  # the installed plugin only
    env['PATH'] = os.pathsep.join([str(Path(venv_bin('t2r')).parent), env['PATH']])
    synth = subprocess.run(
        ['t2r', 'synth', '--out', str(root), '--frames', '8'], env=env, cwd=here, text=True,
        capture_output=True,
    )  # fmt: skip
    assert synth.returncode == 0, synth.stderr
    (root / 'prompts.jsonl').unlink()  # the release has the prompt/ folders only
    lines = usage_lines()
    script = ['set -eu'] + [
        f'echo "### {i} $(date +%s)"; {as_run_here(x, root, tiny_albert)}'
        for i, x in enumerate(lines)
    ]
    result = subprocess.run(
        ['bash', '-c', '\n'.join(script)],
        env=env,
        cwd=here,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        timeout=TIMEOUT_S,
    )
    parts = re.split(r'^### (\d+) \d+$', result.stdout, flags=re.M)
    outputs = {int(k): v for k, v in zip(parts[1::2], parts[2::2], strict=True)}
    (here / 'usage.log').write_text(result.stdout)  # markers carry the start time of each line
    # one folder per run in $W, named by its start time: training, test, test with pictures
    runs = sorted(p for p in (here / WORK).iterdir() if p.is_dir())
    return dict(
        here=here, root=root, lines=lines, result=result, out=outputs, runs=runs, env=env,
        text_model=tiny_albert,
    )  # fmt: skip


def output_of(run, command: str, having: str = '') -> str:
    """The output of the first README line that starts with ``command`` and holds ``having``."""
    k = next(
        i for i, line in enumerate(run['lines']) if line.startswith(command) and having in line
    )
    return run['out'].get(k, '')


def test_the_readme_gives_train_test_pictures_and_one_frame():
    starts = [line.split(' --')[0].split(' $')[0] for line in usage_lines()]
    assert starts[:2] == ['C=projects/T-RadarNet/configs/' + PAPER, 'W=work_dirs/t-radarnet']
    assert starts[2:] == ['t2r create-data', 'mim train mmdet3d', 'mim test mmdet3d'] + [
        'mim test mmdet3d',
        't2r infer',
    ]
    assert (REPO / 'projects' / 'T-RadarNet' / 'configs' / OFFLINE).is_file()


def test_every_command_runs(usage_run):
    result = usage_run['result']
    assert result.returncode == 0, tail(result.stdout, 80)
    assert len(usage_run['out']) == len(usage_run['lines'])


def test_training_writes_a_slim_checkpoint(usage_run):
    from t2r_plugin.compat import load_weights_file

    assert 'Epoch(train) [1]' in output_of(usage_run, 'mim train')
    ckpt = load_weights_file(usage_run['here'] / 'work_dirs/t-radarnet/epoch_1.pth')
    assert any(k.startswith('text_fusion.') for k in ckpt['state_dict'])
    assert not any(k.startswith('text_encoder.encoder.') for k in ckpt['state_dict'])


def test_testing_logs_the_tables_and_every_figure(usage_run):
    out = output_of(usage_run, 'mim test')
    assert '3D AP (R11) by prompt type' in out and '3D AP (R11) by depth' in out
    closing = [x for x in out.splitlines() if 'Epoch(test)' in x and 'Talk2Radar/' in x]
    assert closing and 'Talk2Radar/EAA/mAP_3d_R11: ' in closing[-1] and '(+' in closing[-1]
    logs = sorted((usage_run['here'] / 'work_dirs/t-radarnet').glob('*/*.json'))
    figures = json.loads(logs[0].read_text())
    assert len([k for k in figures if k.startswith('Talk2Radar/')]) > 100
    assert None not in figures.values()


def test_pictures_are_written_per_prompt(usage_run):
    pictures = sorted((usage_run['here'] / 'work_dirs/t-radarnet').glob('*/pictures/*.png'))
    assert pictures, tail(output_of(usage_run, 'mim test', having='--show-dir'), 30)


def test_one_frame_with_own_prompts(usage_run):
    out = output_of(usage_run, 't2r infer')
    assert "'the car in front of us':" in out and "the frame's objects: " in out
    assert (usage_run['here'] / 'answer.png').is_file()


# --- the paper's config on the release layout (what the usage run converted, trained, tested)


def split_infos(run) -> dict:
    infos = {}
    for split in ('train', 'val', 'test'):
        with open(run['root'] / SENSOR / f'talk2radar_infos_{split}.pkl', 'rb') as f:
            infos[split] = pickle.load(f)['data_list']
    return infos


def logged_evaluations(folder: Path) -> list:
    """The evaluation results in the JSON logs under ``folder``, one dict per validation / test
    (mmengine writes each to the run's log and to its scalars file)."""
    found = []
    for path in sorted(folder.rglob('*.json')):
        for line in path.read_text().splitlines():
            record = json.loads(line) if line.startswith('{') else {}
            if 'Talk2Radar/num_samples' in record and record not in found:
                found.append(record)
    return found


def assert_tables(out: str) -> None:
    """The metric's EAA and DCA tables and headline figures in the output."""
    assert 'Entire annotated area (EAA)' in out, tail(out)
    assert 'Driving corridor area (DCA)' in out, tail(out)
    assert 'Talk2Radar/EAA/mAP_3d_R11' in out and 'Talk2Radar/DCA/mAP_3d_R11' in out


def test_create_data_converts_the_three_splits_of_the_release(usage_run):
    infos = split_infos(usage_run)
    assert infos['train'] and infos['val'] and infos['test']
    assert all(not info.get('instances') for info in infos['test'])  # labels are not public


def test_the_paper_config_trains_with_the_local_text_model_and_validates(usage_run):
    out = output_of(usage_run, 'mim train')
    # the config as the runner got it (pretty_text may wrap a long path onto the next line)
    path = re.escape(str(usage_run['text_model']))
    assert re.search(r"model_name_or_path=\s*'" + path, out), tail(out)
    assert 'Epoch(train)' in out and 'Epoch(val)' in out, tail(out)
    assert_tables(out)
    validations = logged_evaluations(usage_run['runs'][0])
    num_val = len(split_infos(usage_run)['val'])
    assert [r['Talk2Radar/num_samples'] for r in validations] == [num_val]


def test_mim_test_evaluates_the_labelled_val_split(usage_run):
    out = output_of(usage_run, 'mim test')
    assert 'Epoch(test)' in out, tail(out)
    assert_tables(out)
    (validation,) = logged_evaluations(usage_run['runs'][0])
    (test,) = logged_evaluations(usage_run['runs'][1])
    assert test['Talk2Radar/num_samples'] == len(split_infos(usage_run)['val'])
    gt = [k for k in test if k.endswith('_num_gt')]  # the same ground truth
    assert gt and all(test[k] == validation[k] for k in gt)


def test_the_submission_config_writes_one_label_file_per_test_frame(usage_run):
    """``-radar5-test.py``: KITTI predictions of the unlabelled test split, no metrics."""
    here = usage_run['here']
    submission = here / 'submission'
    config = here / 'projects' / 'T-RadarNet' / 'configs' / SUBMISSION
    submitted = run_command(
        [venv_bin('mim'), 'test', 'mmdet3d', str(config), '--checkpoint']
        + [str(here / WORK / 'epoch_1.pth'), '--work-dir', str(here / 'submission_work')]
        + ['--cfg-options', f'data_root={usage_run["root"]}/']
        + text_model_options(usage_run['text_model'])
        + [f'test_evaluator.submission_dir={submission}'],
        timeout=TIMEOUT_S,
        env=usage_run['env'],
        cwd=here,
    )
    assert submitted.returncode == 0, tail(submitted.stdout)
    assert 'format_only, no metrics' in submitted.stdout
    files = sorted(p.name for p in submission.iterdir())
    # one label file per test frame, and the marker that lets a later run replace the folder
    test_frames = [info['frame_id'] for info in split_infos(usage_run)['test']]
    assert files == sorted([SUBMISSION_MARKER] + [f'{frame}.txt' for frame in test_frames])
