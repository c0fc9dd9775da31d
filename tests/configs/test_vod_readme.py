"""The two commands of README.md's "VoD detection" section, run as written.

The shell block is read from the README and run with bash from a folder that holds the
repository's ``configs/`` (a link) and a synthetic VoD release at ``data/vod`` (``t2r synth
--no-prompts``: each sensor folder with ``ImageSets/``, ``training/``, ``testing/``, no prompts).
One thing differs from a real run: the train line gets ``train_cfg.max_epochs=1
train_dataloader.dataset.indices=2`` appended to its ``--cfg-options`` (one short epoch instead
of 80; the training loop validates after its last epoch). The plugin comes from the installed
package only, as for a user.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from tests import REPO
from tests.training.train_setup import subprocess_env, tail, venv_bin

pytestmark = pytest.mark.slow

README = REPO / 'README.md'
TIMEOUT_S = 900


def vod_lines() -> list:
    """The lines of the shell block of the "VoD detection" section."""
    text = README.read_text()
    section = text[text.index('## VoD detection') :]
    section = section[: section.index('\n## ', 1)]
    block = section.split('```bash\n', 1)[1].split('```', 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def test_the_section_is_create_data_then_mim_train():
    lines = vod_lines()
    assert [line.split(' --')[0] for line in lines] == [
        't2r create-data',
        'mim train mmdet3d configs/vod/pointpillars_hv_secfpn_4xb4-cosine-80e_vod-radar5.py',
    ]
    assert '--no-prompts' in lines[0] and 'data_root=data/vod/' in lines[1]


def test_the_two_commands_give_an_evaluated_pointpillars_radar_model(tmp_path):
    (tmp_path / 'configs').symlink_to(REPO / 'configs')
    env = subprocess_env(threads=1)
    env.pop('PYTHONPATH')  # the installed plugin only
    env['PATH'] = os.pathsep.join([str(Path(venv_bin('t2r')).parent), env['PATH']])
    synth = subprocess.run(
        ['t2r', 'synth', '--out', 'data/vod', '--frames', '12', '--no-prompts'],
        env=env,
        cwd=tmp_path,
        text=True,
        capture_output=True,
    )
    assert synth.returncode == 0, synth.stderr
    lines = vod_lines()
    lines[1] += ' train_cfg.max_epochs=1 train_dataloader.dataset.indices=2'
    result = subprocess.run(
        ['bash', '-c', '\n'.join(['set -eu', *lines])],
        env=env,
        cwd=tmp_path,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        timeout=TIMEOUT_S,
    )
    out = result.stdout
    assert result.returncode == 0, tail(out, 80)
    for split in ('train', 'val', 'test'):
        assert (tmp_path / 'data/vod/radar_5frames' / f'vod_infos_{split}.pkl').is_file()
    assert "type='VoDDataset'" in out and 'Epoch(train) [1]' in out
    # the devkit's tables, then the closing validation line with the headline figures
    assert 'Entire annotated area (EAA)' in out and 'Driving corridor area (DCA)' in out
    assert '2D AP' in out
    closing = [x for x in out.splitlines() if 'Epoch(val)' in x and 'VoD/EAA/mAP_3d_R11: ' in x]
    assert closing, tail(out, 40)
    work = tmp_path / 'work_dirs' / 'pointpillars_hv_secfpn_4xb4-cosine-80e_vod-radar5'
    assert (work / 'epoch_1.pth').is_file()
