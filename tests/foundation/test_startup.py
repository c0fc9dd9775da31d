"""The commands that need no model import no training stack (checked through ``sys.modules``).

Each command runs in a fresh interpreter exactly as the ``t2r`` console script runs it
(``t2r_plugin.cli:main``); afterwards the process lists which heavy packages it imported.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import t2r_plugin.datasets
import t2r_plugin.evaluation
from tests import REPO
from tests.cli_helpers import HEAVY, run_light  # noqa: E402


@pytest.fixture(scope='module')
def dataset(tmp_path_factory) -> Path:
    """A 6-frame synthetic set written by ``t2r synth`` itself (checked to be light)."""
    root = tmp_path_factory.mktemp('startup') / 'synth'
    report = run_light('synth', '--out', str(root), '--frames', '6', '--seed', '3')
    assert report['code'] == 0 and report['heavy'] == []
    return root


@pytest.mark.parametrize('args', [['--help'], ['--version'], []])
def test_help_and_version_import_no_stack(args):
    report = run_light(*args)
    assert report['code'] == 0
    assert report['heavy'] == []


def test_create_data_imports_no_stack(dataset, tmp_path):
    report = run_light('create-data', '--root', str(dataset), '--out', str(tmp_path / 'infos'))
    assert report['code'] == 0 and report['heavy'] == []
    assert sorted(p.name for p in (tmp_path / 'infos').iterdir()) == [
        'talk2radar_infos_test.pkl',
        'talk2radar_infos_train.pkl',
        'talk2radar_infos_val.pkl',
    ]


def test_vod_synth_and_create_data_without_prompts_import_no_stack(tmp_path):
    root = tmp_path / 'vod'
    report = run_light('synth', '--out', str(root), '--frames', '6', '--no-prompts')
    assert report['code'] == 0 and report['heavy'] == []
    out = tmp_path / 'infos'
    report = run_light('create-data', '--root', str(root), '--out', str(out), '--no-prompts')
    assert report['code'] == 0 and report['heavy'] == []
    assert sorted(p.name for p in out.iterdir()) == [
        'vod_infos_test.pkl',
        'vod_infos_train.pkl',
        'vod_infos_val.pkl',
    ]


def test_eval_imports_no_stack(dataset, tmp_path):
    labels = dataset / 'radar_5frames' / 'training' / 'label_2'
    predictions = shutil.copytree(labels, tmp_path / 'predictions')  # one folder is refused
    out = tmp_path / 'figures.json'
    report = run_light(
        'eval', '--gt-labels', str(labels), '--pred-labels', str(predictions), '--json', str(out)
    )
    assert report['code'] == 0 and report['heavy'] == []
    # the labelled frames: train and val under training/ (test frames are under testing/)
    assert json.loads(out.read_text())['num_frames'] == len(list(labels.iterdir()))


def test_stats_imports_no_stack(dataset, tmp_path):
    out, png = tmp_path / 'stats.json', tmp_path / 'stats.png'
    report = run_light('stats', '--root', str(dataset), '--json', str(out), '--png', str(png))
    assert report['code'] == 0 and report['heavy'] == []
    assert 'referents by class' in report['stdout']
    assert json.loads(out.read_text())['frames'] == 6 and png.stat().st_size > 10_000


def test_failing_light_command_imports_no_stack(tmp_path):
    report = run_light(
        'eval', '--gt-labels', str(tmp_path / 'absent'), '--pred-labels', str(tmp_path)
    )
    assert report['code'] == 2 and report['heavy'] == []


@pytest.mark.parametrize(
    'module',
    [
        't2r_plugin',
        't2r_plugin.errors',
        't2r_plugin.io.kitti',
        't2r_plugin.datasets',
        't2r_plugin.datasets.vod_converter',
        't2r_plugin.datasets.synthetic',
        't2r_plugin.datasets.prompt_tags',
        't2r_plugin.evaluation',
        't2r_plugin.evaluation.functional.annotations',
        't2r_plugin.evaluation.functional.vod_eval',
        't2r_plugin.cli',
        't2r_plugin.stats',
        't2r_plugin.progress',
        't2r_plugin.io.outputs',
        't2r_plugin.io.safe_load',
        't2r_plugin.datasets.point_checks',
        't2r_plugin.evaluation.functional.label_dirs',
    ],
)
def test_light_modules(module):
    code = f'import sys, {module}; print(sorted(m for m in {HEAVY!r} if m in sys.modules))'
    proc = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, cwd=REPO, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == '[]'


@pytest.mark.parametrize('package', [t2r_plugin.datasets, t2r_plugin.evaluation])
def test_every_public_name_is_importable(package):
    for name in package.__all__:
        assert getattr(package, name) is not None
        assert name in dir(package)
    with pytest.raises(AttributeError, match='no attribute'):
        package.NoSuchName  # noqa: B018
