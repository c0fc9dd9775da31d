"""Pictures and pages of ``t2r infer`` and the inferencer: camera view beside the BEV with
``--image --calib``, the BEV alone without, one interactive page for every prompt."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import t2r_plugin  # noqa: F401
from t2r_plugin.cli import main
from t2r_plugin.config_files import DEMO_CONFIG, config_file

CONFIG = str(config_file(DEMO_CONFIG))
PROMPTS = ['the car on the left', 'the cyclist ahead']


def test_cli_pictures_and_page(frame, checkpoint, tmp_path, capsys):
    show, page = tmp_path / 'answer.png', tmp_path / 'answer.html'
    args = ['infer', CONFIG, checkpoint, '--points', frame['points'], '--calib', frame['calib']]
    for prompt in PROMPTS:
        args += ['--prompt', prompt]
    args += ['--image', frame['image'], '--show', str(show), '--html', str(page)]
    assert main(args + ['--score-thr', '0.0']) == 0
    out = capsys.readouterr().out
    assert f'picture: {show}' in out and f'page: {page}' in out
    for png in (show, tmp_path / 'answer_1.png'):
        with Image.open(png) as img:
            width, height = img.size
        assert width > 2 * height  # the camera view (1936 x 1216) beside the BEV
    text = page.read_text(encoding='utf-8')
    assert all(p in text for p in PROMPTS) and 'Plotly.newPlot' in text


def test_bad_picture_options_fail_before_the_model(frame, checkpoint, tmp_path, capsys):
    base = ['infer', CONFIG, checkpoint, '--points', frame['points'], '--prompt', 'the car']
    show = ['--show', str(tmp_path / 'a.png')]
    assert main(base + ['--image', frame['image']] + show) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and '--image' in err and 'needs --calib' in err
    assert main(base + ['--calib', frame['calib'], '--image', str(tmp_path / 'no.jpg')] + show) == 2
    assert 'image file not found' in capsys.readouterr().err
    assert main(base + ['--html', str(tmp_path / 'missing' / 'a.html')]) == 2
    assert 'does not exist' in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_visualize_without_an_image_is_the_bev(inferencer, frame, tmp_path):
    results = inferencer(frame['points'], PROMPTS, score_thr=0.0)
    results[0]['gt_bboxes_3d'] = [[20.0, 0.0, -1.0, 4.0, 1.8, 1.6, 0.0]]
    results[0]['gt_labels_3d'] = [2]
    bev = inferencer.visualize(frame['points'], results)
    both = inferencer.visualize(
        frame['points'], results, image=frame['image'], calib=frame['calib']
    )
    assert len(bev) == len(both) == 2
    assert bev[0].shape[1] < 1.2 * bev[0].shape[0]  # the BEV alone: about square
    assert both[0].shape[1] > 2 * both[0].shape[0]
    with pytest.raises(ValueError, match='calibration'):
        inferencer.visualize(frame['points'], results, image=frame['image'])
    out = inferencer.to_html(frame['points'], results, str(tmp_path / 'p.html'), title='x')
    assert Path(out).stat().st_size > 1_000_000
    assert np.asarray(bev[0]).dtype == np.uint8
