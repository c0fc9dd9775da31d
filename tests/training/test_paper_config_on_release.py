"""Shown: the paper's Radar5 config on the release layout, as a user runs it.

The release tree (``release_root``: every sensor folder with ``ImageSets/``, ``training/`` and
``testing/`` without labels, as the Talk2Radar / VoD release lays it out; one prompt per frame)
is converted with ``t2r create-data``; the paper's T-RadarNet config is trained for one epoch
of one iteration with ``mim train`` and tested with ``mim test``, with the tiny ALBERT swapped in by
``--cfg-options`` (nothing else of the model changes: the paper's 320 x 320 grid). Validation
and test both evaluate the labelled val split and print the EAA / DCA tables.
"""

from __future__ import annotations

import json
import pickle
import re
import shutil
from pathlib import Path

import pytest

from t2r_plugin.evaluation.metrics.base_vod_metric import SUBMISSION_MARKER
from t2r_plugin.testing import text_model_options
from tests import REPO
from tests.training.train_setup import load_checkpoint, run_command, subprocess_env, tail
from tests.training.train_setup import venv_bin as bin_path

pytestmark = pytest.mark.slow

CONFIG = (
    REPO
    / 'projects/T-RadarNet/configs'
    / 't-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py'
)
SUBMISSION_CONFIG = CONFIG.with_name(CONFIG.name.replace('-radar5.py', '-radar5-test.py'))
SENSOR = 'radar_5frames'
TIMEOUT_S = 600


@pytest.fixture
def release_copy(request, tmp_path) -> Path:
    """A writable copy of the release tree, with no manifest: only what the release ships.

    Taken from the ``release_root`` fixture; the shared synthetic set (release layout plus a
    multi-prompt manifest) where that fixture is not available.
    """
    try:
        source = request.getfixturevalue('release_root')
    except pytest.FixtureLookupError:
        source = request.getfixturevalue('synthetic_set')
    root = tmp_path / 'talk2radar'
    shutil.copytree(source.root, root)
    for manifest in root.rglob('prompts.jsonl'):
        manifest.unlink()
    for infos in root.rglob('*.pkl'):
        infos.unlink()
    return root


def user_env() -> dict:
    env = subprocess_env(threads=1)
    env.pop('PYTHONPATH')  # the plugin comes from the installed package, as for a user
    return env


def options(root: Path, tiny_albert: Path) -> list:
    """What a user on a CPU with a local ALBERT copy passes: data, text model, a short run."""
    loaders = ('train_dataloader', 'val_dataloader', 'test_dataloader')
    return [
        f'data_root={root}/',
        *text_model_options(tiny_albert),
        'train_cfg.max_epochs=1',
        'train_cfg.val_interval=1',
        'train_dataloader.batch_size=2',
        'train_dataloader.dataset.indices=2',  # one iteration
        *(f'{loader}.num_workers=0' for loader in loaders),
        *(f'{loader}.persistent_workers=False' for loader in loaders),
        'model.pts_bbox_head.separate_head.dcn_config.type=DCNTorch',  # mmcv's DCN, faster on CPU
        'default_hooks.logger.interval=1',
    ]


def logged_evaluations(work: Path, skip=()) -> list:
    """The evaluation results in the JSON logs under ``work`` (but not in ``skip``), one dict
    per validation / test (mmengine writes each to the run's log and to its scalars file)."""
    found = []
    for path in sorted(set(work.rglob('*.json')) - set(skip)):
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


def test_paper_config_trains_and_tests_on_the_converted_release(release_copy, tiny_albert):
    root = release_copy
    infos = root / SENSOR
    env = user_env()
    created = run_command(
        [
            bin_path('t2r'),
            'create-data',
            '--root',
            str(root),
            '--sensor',
            SENSOR,
            '--out',
            str(infos),
        ],
        timeout=TIMEOUT_S,
        env=env,
        cwd=root.parent,
    )
    assert created.returncode == 0, tail(created.stdout)
    splits = {}
    for split in ('train', 'val', 'test'):
        with open(infos / f'talk2radar_infos_{split}.pkl', 'rb') as f:
            splits[split] = pickle.load(f)['data_list']
    num_val = len(splits['val'])
    assert num_val > 0 and len(splits['train']) > 0
    assert all(not info.get('instances') for info in splits['test'])  # labels are not public

    work = root.parent / 'work'
    cfg_options = options(root, tiny_albert)
    trained = run_command(
        [bin_path('mim'), 'train', 'mmdet3d', str(CONFIG), '--work-dir', str(work)]
        + ['--cfg-options', *cfg_options],
        timeout=TIMEOUT_S,
        env=env,
        cwd=root.parent,
    )
    out = trained.stdout
    assert trained.returncode == 0, tail(out)
    # the config as the runner got it (pretty_text may wrap a long path onto the next line)
    assert re.search(r"model_name_or_path=\s*'" + re.escape(str(tiny_albert)), out)
    assert 'Epoch(train)' in out and 'Epoch(val)' in out, tail(out)
    assert_tables(out)
    validations = logged_evaluations(work)
    assert [r['Talk2Radar/num_samples'] for r in validations] == [num_val]
    checkpoint = work / 'epoch_1.pth'
    train_logs = list(work.rglob('*.json'))
    state = load_checkpoint(checkpoint)['state_dict']
    assert any(k.startswith('text_fusion.') for k in state)

    tested = run_command(
        [bin_path('mim'), 'test', 'mmdet3d', str(CONFIG), '--checkpoint', str(checkpoint)]
        + ['--work-dir', str(work), '--cfg-options', *cfg_options],
        timeout=TIMEOUT_S,
        env=env,
        cwd=root.parent,
    )
    out = tested.stdout
    assert tested.returncode == 0, tail(out)
    assert 'Epoch(test)' in out, tail(out)
    assert_tables(out)
    # the test loop evaluates the labelled val split: its samples, the same ground truth
    test = logged_evaluations(work, skip=train_logs)
    assert len(test) == 1 and test[0]['Talk2Radar/num_samples'] == num_val
    gt = [k for k in test[0] if k.endswith('_num_gt')]
    assert gt and all(test[0][k] == validations[0][k] for k in gt)

    # the submission config: KITTI predictions of the unlabelled test split, no metrics
    submission = root.parent / 'submission'
    submitted = run_command(
        [bin_path('mim'), 'test', 'mmdet3d', str(SUBMISSION_CONFIG), '--checkpoint']
        + [str(checkpoint), '--work-dir', str(work), '--cfg-options', *cfg_options]
        + [f'test_evaluator.submission_dir={submission}'],
        timeout=TIMEOUT_S,
        env=env,
        cwd=root.parent,
    )
    assert submitted.returncode == 0, tail(submitted.stdout)
    assert 'format_only, no metrics' in submitted.stdout
    files = sorted(p.name for p in submission.iterdir())
    # one label file per test frame, and the marker that lets a later run replace the folder
    assert files == sorted(
        [SUBMISSION_MARKER] + [f'{info["frame_id"]}.txt' for info in splits['test']]
    )
