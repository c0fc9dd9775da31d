"""mmdet3d's own visualisation path, as a user runs it: ``mim test mmdet3d CONFIG --checkpoint
CKPT --show-dir DIR --task lidar_det`` on a shipped config writes one picture per prompt, named
by prompt id, with the plugin's visualizer (no open3d); ``--show`` without a display says in
one line what to use and the run still succeeds."""

import pytest
from mmengine.runner import save_checkpoint
from PIL import Image

from t2r_plugin.config_files import DEMO_CONFIG
from tests import REPO
from tests.training.train_setup import run_command, subprocess_env, tail, venv_bin

pytestmark = pytest.mark.slow

CONFIG = REPO / 'configs' / DEMO_CONFIG
#: The first 6 validation samples: 2 frames with 3 prompts each.
SAMPLES = 6


@pytest.fixture(scope='module')
def checkpoint(tmp_path_factory):
    from t2r_plugin.apis import Talk2RadarInferencer

    model = Talk2RadarInferencer(str(CONFIG)).model  # initialised weights: pictures, not answers
    path = tmp_path_factory.mktemp('ckpt') / 'init.pth'
    save_checkpoint({'state_dict': model.state_dict(), 'meta': {}}, str(path))
    return path


def mim_test(root, checkpoint, work_dir, *args):
    env = subprocess_env(threads=2)
    env.pop('PYTHONPATH')  # the plugin comes from the installed package, as for a user
    env.pop('DISPLAY', None)
    env.pop('WAYLAND_DISPLAY', None)
    cmd = [
        venv_bin('mim'), 'test', 'mmdet3d', str(CONFIG), '--checkpoint', str(checkpoint),
        '--work-dir', str(work_dir), *args, '--cfg-options', f'data_root={root}/',
        'test_dataloader.dataset.ann_file=radar_5frames/talk2radar_infos_val.pkl',
        f'test_dataloader.dataset.indices={SAMPLES}',
    ]  # fmt: skip
    proc = run_command(cmd, timeout=400, env=env, cwd=work_dir.parent)
    assert proc.returncode == 0, tail(proc.stdout)
    return proc.stdout


def test_show_dir_writes_one_picture_per_prompt(synthetic_set, checkpoint, tmp_path):
    work_dir = tmp_path / 'work'
    log = mim_test(synthetic_set.root, checkpoint, work_dir, '--show-dir', 'pictures',
                   '--task', 'lidar_det')  # fmt: skip
    assert 'open3d' not in log
    pictures = sorted(work_dir.glob('*/pictures/*.png'))
    names = [p.stem for p in pictures]
    assert len(names) == SAMPLES, log[-3000:]
    frames = sorted({n.rsplit('_', 1)[0] for n in names})
    assert len(frames) == 2 and names == [f'{f}_{k}' for f in frames for k in range(3)]
    for path in pictures:
        with Image.open(path) as img:
            width, height = img.size
        assert width > 2 * height  # the synthetic frames have image_2: camera view + BEV


def test_show_without_a_display_says_what_to_use(synthetic_set, checkpoint, tmp_path):
    work_dir = tmp_path / 'work'
    log = mim_test(synthetic_set.root, checkpoint, work_dir, '--show', '--task', 'lidar_det')
    lines = [line for line in log.splitlines() if 'cannot show pictures' in line]
    assert len(lines) == 1, log[-3000:]
    assert 'no display' in lines[0] and '--show-dir DIR' in lines[0]
    assert not list(work_dir.glob('**/*.png'))
