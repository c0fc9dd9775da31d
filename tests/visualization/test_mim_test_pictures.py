"""mmdet3d's own visualisation path, as a user runs it: ``mim test mmdet3d CONFIG --checkpoint
CKPT --show-dir DIR --task lidar_det`` on a shipped config writes one picture per prompt, named
by prompt id, with the plugin's visualizer (no open3d); ``--show`` without a display says in
one line what to use and the run still succeeds."""

import numpy as np
import pytest
from mmengine.runner import save_checkpoint
from PIL import Image

from t2r_plugin.config_files import DEMO_CONFIG
from t2r_plugin.visualization.boxes import GT_COLOUR, PRED_COLOUR
from tests import REPO
from tests.training.train_setup import run_command, subprocess_env, tail, venv_bin

pytestmark = pytest.mark.slow

CONFIG = REPO / 'configs' / DEMO_CONFIG
VOD_CONFIG = REPO / 'configs/vod/pointpillars_hv_secfpn_4xb4-cosine-80e_vod-radar5.py'
#: The first 6 validation samples: 2 frames with 3 prompts each.
SAMPLES = 6


@pytest.fixture(scope='module')
def checkpoint(tmp_path_factory):
    from t2r_plugin.apis import Talk2RadarInferencer

    model = Talk2RadarInferencer(str(CONFIG)).model  # initialised weights: pictures, not answers
    path = tmp_path_factory.mktemp('ckpt') / 'init.pth'
    save_checkpoint({'state_dict': model.state_dict(), 'meta': {}}, str(path))
    return path


def mim_test(root, checkpoint, work_dir, *args, config=CONFIG, options=None):
    env = subprocess_env(threads=1)
    env.pop('PYTHONPATH')  # the plugin comes from the installed package, as for a user
    env.pop('DISPLAY', None)
    env.pop('WAYLAND_DISPLAY', None)
    if options is None:
        options = ['test_dataloader.dataset.ann_file=radar_5frames/talk2radar_infos_val.pkl',
                   f'test_dataloader.dataset.indices={SAMPLES}']  # fmt: skip
    cmd = [
        venv_bin('mim'), 'test', 'mmdet3d', str(config), '--checkpoint', str(checkpoint),
        '--work-dir', str(work_dir), *args, '--cfg-options', f'data_root={root}/', *options,
    ]  # fmt: skip
    proc = run_command(cmd, timeout=400, env=env, cwd=work_dir.parent)
    assert proc.returncode == 0, tail(proc.stdout)
    return proc.stdout


def test_show_dir_writes_one_picture_per_prompt(synthetic_set, checkpoint, tmp_path):
    work_dir = tmp_path / 'work'
    options = ['test_dataloader.dataset.ann_file=radar_5frames/talk2radar_infos_val.pkl',
               f'test_dataloader.dataset.indices={SAMPLES}',
               'default_hooks.visualization.draw_gt=True']  # fmt: skip
    log = mim_test(synthetic_set.root, checkpoint, work_dir, '--show-dir', 'pictures',
                   '--task', 'lidar_det', options=options)  # fmt: skip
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
        assert pixels_of(path, GT_COLOUR) > 50  # draw_gt=True: the prompt's referents


def test_show_without_a_display_says_what_to_use(synthetic_set, checkpoint, tmp_path):
    work_dir = tmp_path / 'work'
    # two samples: enough to see the line said once per run, not once per sample
    options = ['test_dataloader.dataset.ann_file=radar_5frames/talk2radar_infos_val.pkl',
               'test_dataloader.dataset.indices=2']  # fmt: skip
    log = mim_test(synthetic_set.root, checkpoint, work_dir, '--show', '--task', 'lidar_det',
                   options=options)  # fmt: skip
    lines = [line for line in log.splitlines() if 'cannot show pictures' in line]
    assert len(lines) == 1, log[-3000:]
    assert 'no display' in lines[0] and '--show-dir DIR' in lines[0]
    assert not list(work_dir.glob('**/*.png'))


def pixels_of(path, hex_colour: str) -> int:
    with Image.open(path) as img:
        rgb = np.asarray(img.convert('RGB')).astype(int)
    colour = [int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)]
    return int((np.abs(rgb - colour).sum(-1) < 40).sum())


def test_vod_pictures_with_the_ground_truth_and_a_score_threshold(vod_set, tmp_path):
    """docs/visualization.md's command on a VoD config: the hook's draw_gt=True adds the ground
    truth (green; none without it), --score-thr reaches the pictures: an initialised anchor head
    scores about 0.01 (its prior), so with the model's own threshold lowered too its boxes (red)
    are drawn at 0.001 and none at the default 0.1."""
    from t2r_plugin.apis import Talk2RadarInferencer

    model = Talk2RadarInferencer(str(VOD_CONFIG)).model
    checkpoint = tmp_path / 'init.pth'
    save_checkpoint({'state_dict': model.state_dict(), 'meta': {}}, str(checkpoint))
    work_dir = tmp_path / 'work'
    mim_test(vod_set.root, checkpoint, work_dir, '--show-dir', 'pictures', '--task', 'lidar_det',
             '--score-thr', '0.001', config=VOD_CONFIG,
             options=['test_dataloader.dataset.indices=2',
                      'default_hooks.visualization.draw_gt=True',
                      'model.test_cfg.score_thr=0.001'])  # fmt: skip
    pictures = sorted(work_dir.glob('*/pictures/*.png'))
    assert [p.stem for p in pictures] == sorted(vod_set.split_ids('val')[:2])  # <frame_id>.png
    for path in pictures:
        assert pixels_of(path, GT_COLOUR) > 200 and pixels_of(path, PRED_COLOUR) > 200
