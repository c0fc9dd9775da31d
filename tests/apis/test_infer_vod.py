"""``t2r infer`` and the inferencer on the VoD (no-prompt) configs: the calibration and the
image size reach ``CameraFOVFilter`` as a dataset sample holds them, no ``--prompt`` is needed
for a text-blind detector, and the box table reads as a table.

The model is the shipped PointPillars-radar config with initialised weights (the plumbing, not
the answers) on the session's synthetic VoD set.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from mmengine.runner import save_checkpoint

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.apis import Talk2RadarInferencer
from t2r_plugin.cli import main
from t2r_plugin.cli.infer import box_table, format_score
from t2r_plugin.datasets.transforms.camera_fov import points_in_camera_fov
from t2r_plugin.io.kitti import calib_to_matrices, read_calib
from t2r_plugin.io.vod_release import VOD_IMAGE_SHAPE

REPO = Path(__file__).resolve().parents[2]
CONFIG = str(REPO / 'configs/vod/pointpillars_hv_secfpn_4xb4-cosine-80e_vod-radar5.py')
TEXT_CONFIG = str(
    REPO
    / 'configs/text_conditioned'
    / 'pointpillars_hv_secfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py'
)


@pytest.fixture(scope='module')
def inferencer():
    return Talk2RadarInferencer(CONFIG)


@pytest.fixture(scope='module')
def checkpoint(inferencer, tmp_path_factory):
    path = tmp_path_factory.mktemp('ckpt') / 'init.pth'
    save_checkpoint({'state_dict': inferencer.model.state_dict(), 'meta': {}}, str(path))
    return str(path)


@pytest.fixture(scope='module')
def frame(vod_set):
    label = sorted(Path(vod_set.frame_dir('label_2')).iterdir())[0]
    return dict(
        points=str(Path(vod_set.frame_dir('velodyne')) / f'{label.stem}.bin'),
        calib=str(Path(vod_set.frame_dir('calib')) / f'{label.stem}.txt'),
        image=str(Path(vod_set.frame_dir('image_2')) / f'{label.stem}.jpg'),
        labels=str(label),
    )


def fov_dropped(frame, shape):
    """Points of the frame outside the camera's field of view for an image of ``shape``."""
    points = np.fromfile(frame['points'], np.float32).reshape(-1, 7)
    mats = calib_to_matrices(read_calib(frame['calib']))
    return int(
        (~points_in_camera_fov(points[:, :3], mats['lidar2cam'], mats['cam2img'], shape)).sum()
    )


def test_the_calibration_and_the_image_size_reach_the_camera_fov_filter(inferencer, frame):
    assert not inferencer.takes_prompts and inferencer.needs_calibration == ['CameraFOVFilter']
    (res,) = inferencer(frame['points'], calib=frame['calib'], return_datasamples=True)
    assert res['prompt'] is None
    dropped = res['data_sample'].metainfo['num_fov_dropped_points']
    assert dropped == fov_dropped(frame, VOD_IMAGE_SHAPE) > 0
    # a smaller image (its size read from the image itself) sees less
    small = np.zeros((VOD_IMAGE_SHAPE[0] // 2, VOD_IMAGE_SHAPE[1] // 2, 3), np.uint8)
    (half,) = inferencer(
        frame['points'], calib=frame['calib'], image=small, return_datasamples=True
    )
    want = fov_dropped(frame, small.shape[:2])
    assert half['data_sample'].metainfo['num_fov_dropped_points'] == want > dropped
    with pytest.raises(ValueError, match='CameraFOVFilter, which needs the frame.s calibration'):
        inferencer(frame['points'])


def test_t2r_infer_on_a_vod_config_without_a_prompt(checkpoint, frame, tmp_path, capsys):
    out = tmp_path / 'boxes.json'
    args = ['infer', CONFIG, checkpoint, '--points', frame['points'], '--calib', frame['calib']]
    assert main(args + ['--score-thr', '0', '--json', str(out), '--image', frame['image']]) == 0
    printed = capsys.readouterr().out
    (result,) = json.loads(out.read_text())
    assert result['prompt'] is None and len(result['scores_3d']) > 0
    assert printed.count('(no prompt): ') == 1  # the boxes once
    header = next(line for line in printed.splitlines() if line.startswith('  class '))
    assert header.split()[:9] == ['class', 'score', 'x', 'y', 'z', 'l', 'w', 'h', 'yaw']
    rows = [line for line in printed.splitlines() if line.startswith('  Car ')]
    assert rows and all(len(r.split()[1]) == 6 for r in rows)  # 4 decimals

    # without --calib: one line before the model is built
    assert main(args[:-2]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'CameraFOVFilter' in err and 'give --calib FILE' in err


def test_vod_labels_are_the_ground_truth_of_a_prompt_less_detector(
    checkpoint, frame, tmp_path, capsys
):
    args = ['infer', CONFIG, checkpoint, '--points', frame['points'], '--calib', frame['calib']]
    show, page = tmp_path / 'a.png', tmp_path / 'a.html'
    assert main(args + ['--labels', frame['labels'], '--show', str(show), '--html', str(page)]) == 0
    printed = capsys.readouterr().out
    assert 'ground truth: ' in printed and f'picture: {show}' in printed
    assert '1: ground truth (' in page.read_text(encoding='utf-8')


def test_a_text_model_still_needs_a_prompt(checkpoint, frame, capsys):
    args = ['infer', TEXT_CONFIG, checkpoint, '--points', frame['points']]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'answers prompts; give --prompt TEXT' in err


def test_scores_never_read_as_a_threshold_they_are_below():
    assert format_score(0.0975) == '0.0975'
    assert format_score(0.09996) == '0.0999'  # rounding would print 0.1000
    assert format_score(float(np.float32(0.7))) == '0.7000'  # float32 0.69999999 is 0.7
    assert format_score(1.0) == '1.0000' and format_score(0.0) == '0.0000'
    lines = box_table(
        dict(prompt='the car', bboxes_3d=[[1.0] * 7], scores_3d=[0.0975], label_names=['Car'])
    )
    assert lines[0] == "'the car': 1 boxes"
    assert lines[2].split()[:2] == ['Car', '0.0975']
    # the header's columns stand over the row's values (right-aligned)
    assert lines[1].index('score') + len('score') == lines[2].index('0.0975') + len('0.0975')
    assert lines[1].index('yaw') + len('yaw') == len(lines[2])
    assert box_table(dict(prompt=None, bboxes_3d=[], scores_3d=[], label_names=[])) == [
        '(no prompt): 0 boxes'
    ]
