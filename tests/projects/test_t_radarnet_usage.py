"""The commands of projects/T-RadarNet/README.md's usage section, run as written.

The shell block is read from the README and run line by line with bash, from a folder that
holds the repository's ``projects/`` and ``configs/`` (links) and a synthetic Talk2Radar set
written by ``t2r synth`` at ``ROOT``. Three things differ from a real run, each stated here: the
``_minilm_`` config stands in for the paper's (the ALBERT weights cannot be downloaded here),
the train line gets ``train_cfg.max_epochs=1`` appended to its ``--cfg-options`` (one epoch
instead of 80), and the checkpoint is then ``epoch_1.pth``. The plugin comes from the installed
package only (nothing of the tests is on the path), as for a user.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

from tests import REPO
from tests.training.train_setup import subprocess_env, tail, venv_bin

pytestmark = pytest.mark.slow

README = REPO / 'projects' / 'T-RadarNet' / 'README.md'
PAPER = 't-radarnet_pillar016_second_dfpn_ggf_4xb4-cosine-80e_talk2radar-radar5.py'
OFFLINE = 't-radarnet_pillar016_second_dfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py'
TIMEOUT_S = 900


def usage_lines() -> list:
    """The lines of the first shell block of the usage section."""
    text = README.read_text()
    section = text[text.index('## Usage') : text.index('## Differences from the paper')]
    block = section.split('```shell\n', 1)[1].split('```', 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def as_run_here(line: str, root: Path) -> str:
    """The README line with the three stated differences and ``ROOT`` set."""
    line = line.replace(PAPER, OFFLINE).replace('epoch_80.pth', 'epoch_1.pth')
    if line.startswith('mim train '):
        line += ' train_cfg.max_epochs=1 train_dataloader.dataset.indices=2'
    return re.sub(r'\bROOT\b', str(root), line)


@pytest.fixture(scope='module')
def usage_run(tmp_path_factory):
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
    lines = usage_lines()
    script = ['set -eu'] + [
        f'echo "### {i} $(date +%s)"; {as_run_here(x, root)}' for i, x in enumerate(lines)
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
    return dict(here=here, root=root, lines=lines, result=result, out=outputs)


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
