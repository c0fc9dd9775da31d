"""Silent wrong results become errors: checkpoints that do not fit, misread point widths,
thresholds outside [0, 1], hostile prompt characters, degenerate boxes, mixed-up folders."""

import copy
import math
import re
import warnings

import numpy as np
import pytest
from mmdet3d.registry import TRANSFORMS

from t2r_plugin.apis import Talk2RadarInferencer, normalize_prompt
from t2r_plugin.apis.inferencer import check_score_thr, read_points_for
from t2r_plugin.cli import main
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import parse_label_line

from .probe_helpers import lidar_like_points

CAR = 'Car 0.00 0 -1.57 100.0 200.0 300.0 400.0 1.50 1.80 4.00 1.0 1.6 12.0 -1.57'


@pytest.fixture(scope='module')
def inferencer(demo_config, checkpoints):
    return Talk2RadarInferencer(demo_config, checkpoints['full'])


# --------------------------------------------------------------------------------------------
# checkpoints


def test_checkpoints_that_do_not_fit_the_model_are_errors(demo_config, checkpoints, radar_frame):
    # the text-blind twin's checkpoint under T-RadarNet: the fusion would stay random
    with pytest.raises(InvalidInputError) as err:
        Talk2RadarInferencer(demo_config, checkpoints['text_blind'])
    assert 'text_blind.pth: does not fit the model' in str(err.value)
    assert 'model tensors missing from the checkpoint (text_fusion: ' in str(err.value)
    assert '--allow-partial' in str(err.value)
    # an empty state_dict: an error even when partial loading is allowed
    for allow in (False, True):
        with pytest.raises(InvalidInputError, match='empty.pth: .*empty state_dict'):
            Talk2RadarInferencer(demo_config, checkpoints['empty'], allow_partial=allow)
    # the explicit escape hatch loads what fits, loudly
    with pytest.warns(UserWarning, match='does not fit the model.*loading the'):
        partial = Talk2RadarInferencer(demo_config, checkpoints['text_blind'], allow_partial=True)
    assert partial.load_report.missing and partial.load_report.loaded > 0
    # the CLI: one line, exit 2
    args = ['infer', demo_config, checkpoints['text_blind'], '--points', radar_frame['points']]
    assert main(args + ['--prompt', 'the car']) == 2


def test_frozen_text_encoder_may_be_absent_from_a_checkpoint(
    demo_config, checkpoints, radar_frame, inferencer
):
    light = Talk2RadarInferencer(demo_config, checkpoints['no_encoder'])
    heavy = Talk2RadarInferencer(demo_config, checkpoints['with_encoder'])
    assert light.load_report.fits and heavy.load_report.fits
    assert len(light.load_report.expected_missing) > 0 and not heavy.load_report.expected_missing
    assert all(k.startswith('text_encoder.encoder.') for k in light.load_report.expected_missing)
    prompts = ['the car on the left', 'the cyclist ahead']
    want = inferencer(radar_frame['points'], prompts, score_thr=0.0)
    for other in (light, heavy):
        for x, y in zip(other(radar_frame['points'], prompts, score_thr=0.0), want, strict=True):
            np.testing.assert_allclose(x['scores_3d'], y['scores_3d'], rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------------------------------------
# point width


def test_a_lidar_file_read_as_radar_is_an_error(inferencer, tmp_path):
    lidar = lidar_like_points(700)  # 700 x 16 bytes = 400 x 28: also a "radar" size
    path = tmp_path / 'lidar.bin'
    lidar.tofile(path)
    problem = r'lidar\.bin: does not read as 7-feature points .*time value'
    loader = TRANSFORMS.build(dict(type='LoadTalk2RadarPoints'))
    with pytest.raises(InvalidInputError, match=problem):
        loader(dict(lidar_points=dict(lidar_path=str(path), num_pts_feats=7)))
    assert loader(dict(lidar_points=dict(lidar_path=str(path), num_pts_feats=4)))[
        'points'
    ].shape == (700, 4)
    with pytest.raises(InvalidInputError, match=problem):
        inferencer(str(path), 'the car')
    with pytest.raises(InvalidInputError, match='<points array>: does not read as'):
        inferencer(lidar.reshape(-1, 7), 'the car')
    # the check follows the config's loader (its column names, check_layout=False)
    cfg = copy.deepcopy(inferencer.cfg)
    cfg.test_dataloader.dataset.pipeline[0]['check_layout'] = False
    assert read_points_for(cfg, str(path)).shape == (400, 7)


def test_the_converter_refuses_a_lidar_file_in_a_radar_folder(synthetic_set_copy, tmp_path):
    from t2r_plugin.datasets.vod_converter import create_info_files

    velodyne = synthetic_set_copy.frame_dir('velodyne')
    import os

    name = sorted(os.listdir(velodyne))[0]
    lidar_like_points(700).tofile(os.path.join(velodyne, name))
    with pytest.raises(InvalidInputError, match=rf'{name}: does not read as 7-feature points'):
        create_info_files(synthetic_set_copy.root, synthetic_set_copy.sensor, str(tmp_path / 'o'))


# --------------------------------------------------------------------------------------------
# thresholds and prompts


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, -0.1, 1.5, '0.5x', None, True])
def test_score_thresholds_outside_the_unit_interval_are_refused(bad, inferencer, radar_frame):
    with pytest.raises(ValueError, match='score threshold must be a number in \\[0, 1\\]'):
        check_score_thr(bad)
    with pytest.raises(ValueError, match='score threshold'):
        inferencer(radar_frame['points'], 'the car', score_thr=bad)
    assert check_score_thr(0) == 0.0 and check_score_thr(1) == 1.0


@pytest.mark.parametrize('text', ['nan', 'inf', '-1', '2'])
def test_cli_score_threshold_is_checked_before_the_model(text, demo_config, radar_frame, capsys):
    args = ['infer', demo_config, 'absent.pth', '--points', radar_frame['points']]
    assert main(args + ['--prompt', 'the car', '--score-thr', text]) == 2
    err = capsys.readouterr().err
    assert 'score threshold must be a number in [0, 1]' in err and 'absent.pth' not in err


def test_prompt_bom_is_stripped_and_control_characters_refused():
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert normalize_prompt('\ufeffthe car on the left') == 'the car on the left'
        assert normalize_prompt('the car\ufeff on the left') == 'the car on the left'
    for bad, what in (('the\x00car', 'U+0000'), ('the car\x07', 'U+0007'), ('a\x1bcar', 'U+001B')):
        with pytest.raises(ValueError, match=re.escape(f'holds the control character {what}')):
            normalize_prompt(bad)
    with pytest.raises(ValueError, match='not valid UTF-8 text \\(byte 0xe9'):
        normalize_prompt('caf\udce9 car')  # a command-line byte that was not UTF-8


# --------------------------------------------------------------------------------------------
# boxes and folders


@pytest.mark.parametrize('size', ['0.00 1.80 4.00', '1.50 0.00 4.00', '1.50 -1.80 4.00'])
def test_zero_and_negative_box_sizes_are_refused_everywhere(size, tmp_path, capsys):
    line = CAR.replace('1.50 1.80 4.00', size)
    with pytest.raises(InvalidInputError, match='box size .* must be > 0'):
        parse_label_line(line, 'x.txt:1')
    gt, pred = tmp_path / 'gt', tmp_path / 'pred'
    gt.mkdir()
    pred.mkdir()
    (gt / '00001.txt').write_text(CAR + '\n')
    (pred / '00001.txt').write_text(line + ' 0.9\n')
    assert main(['eval', '--gt-labels', str(gt), '--pred-labels', str(pred)]) == 2
    assert f'{pred / "00001.txt"}:1: box size' in capsys.readouterr().err


def test_eval_refuses_one_folder_as_ground_truth_and_predictions(tmp_path, capsys):
    gt = tmp_path / 'gt'
    gt.mkdir()
    (gt / '00001.txt').write_text(CAR + '\n')
    (tmp_path / 'link').symlink_to(gt)
    for pred in (gt, tmp_path / 'link'):
        assert main(['eval', '--gt-labels', str(gt), '--pred-labels', str(pred)]) == 2
        assert 'is the ground-truth folder' in capsys.readouterr().err
