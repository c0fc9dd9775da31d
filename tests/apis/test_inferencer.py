"""Talk2RadarInferencer and `t2r infer` on real files: prompts, point files, bad input."""

import warnings

import numpy as np
import pytest

import t2r_plugin  # noqa: F401
from t2r_plugin.apis import Talk2RadarInferencer, normalize_prompt
from t2r_plugin.cli import main
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from t2r_plugin.errors import InvalidInputError

CONFIG = str(config_file(DEMO_CONFIG))


def test_answers_each_prompt_with_boxes_in_both_frames(inferencer, frame):
    prompts = ['the car on the left', 'pedestrians moving away from us', 'the cyclist ahead']
    results = inferencer(frame['points'], prompts, calib=frame['calib'], score_thr=0.0)
    assert [r['prompt'] for r in results] == prompts
    for res in results:
        n = len(res['scores_3d'])
        assert np.asarray(res['bboxes_3d']).reshape(-1, 7).shape == (n, 7)
        assert len(res['labels_3d']) == len(res['label_names']) == n
        assert set(res['label_names']) <= {'Pedestrian', 'Cyclist', 'Car'}
        assert len(res['kitti_lines']) <= n  # boxes outside the image are dropped
        for line in res['kitti_lines']:
            assert len(line.split()) == 16


def test_multi_prompt_equals_single_prompt_calls(inferencer, frame):
    prompts = ['the car on the left', 'the cyclist on the right 10 to 20 m ahead']
    together = inferencer(frame['points'], prompts, score_thr=0.0)
    for prompt, res in zip(prompts, together, strict=True):
        alone = inferencer(frame['points'], prompt, score_thr=0.0)[0]
        np.testing.assert_allclose(res['bboxes_3d'], alone['bboxes_3d'], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(res['scores_3d'], alone['scores_3d'], rtol=1e-4, atol=1e-5)
        assert res['labels_3d'] == alone['labels_3d']


def test_array_input_equals_file_input(inferencer, frame):
    points = np.fromfile(frame['points'], dtype=np.float32).reshape(-1, 7)
    a = inferencer(points, 'the car ahead', score_thr=0.0)[0]
    b = inferencer(frame['points'], 'the car ahead', score_thr=0.0)[0]
    assert a['scores_3d'] == b['scores_3d']


def test_bad_prompts(inferencer, frame):
    with pytest.raises(ValueError, match='prompt #0 is empty'):
        inferencer(frame['points'], '   ')
    with pytest.raises(ValueError, match='no prompt'):
        inferencer(frame['points'], [])
    long_prompt = ' '.join(['the red car on the left moving away'] * 8)
    with pytest.warns(UserWarning, match='truncated'):
        inferencer(frame['points'], long_prompt)


def test_non_ascii_prompts_are_normalised():
    assert (
        normalize_prompt('the car 10\u201320 m ahead, \u201cmoving away\u201d')
        == 'the car 10-20 m ahead, "moving away"'
    )
    assert normalize_prompt('the caf\u00e9 cyclist') == 'the cafe cyclist'
    with pytest.warns(UserWarning, match='non-ASCII'):
        assert normalize_prompt('the car \u5de6') == 'the car \u5de6'
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        normalize_prompt('plain ascii prompt')


def test_bad_points(inferencer, frame, tmp_path):
    lidar_width = tmp_path / 'lidar.bin'
    np.zeros((10, 4), np.float32).tofile(lidar_width)
    with pytest.raises(InvalidInputError, match='lidar.bin.*not a multiple of 7'):
        inferencer(str(lidar_width), 'the car')
    with pytest.raises(InvalidInputError, match=r'shape \(10, 4\)'):
        inferencer(np.zeros((10, 4), np.float32), 'the car')
    nan = np.ones((5, 7), np.float32)
    nan[2, 1] = np.nan
    with pytest.raises(InvalidInputError, match='NaN'):
        inferencer(nan, 'the car')
    with pytest.raises(InvalidInputError, match='not found'):
        inferencer(str(tmp_path / 'missing.bin'), 'the car')


def test_missing_checkpoint_is_a_clear_error(tmp_path, capsys, frame):
    with pytest.raises(FileNotFoundError, match='checkpoint not found'):
        Talk2RadarInferencer(CONFIG, str(tmp_path / 'nope.pth'))
    code = main(
        [
            'infer',
            CONFIG,
            str(tmp_path / 'nope.pth'),
            '--points',
            frame['points'],
            '--prompt',
            'the car',
        ]
    )
    assert code == 2
    assert 'checkpoint not found' in capsys.readouterr().err
