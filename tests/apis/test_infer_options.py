"""``t2r infer`` options that change the config or add to the pictures: ``--cfg-options``,
``--score-thr`` below the model's own threshold, ``--labels`` (the objects of a KITTI label file,
with the calibration).

The checkpoint (`low_score_checkpoint`, tests/apis/conftest.py) is the demo T-RadarNet with
initialised weights whose heatmap prior is
``sigmoid(-3) = 0.047``: every score lies below the model's ``score_threshold`` of 0.1, so
the model itself returns nothing unless the threshold reaches it.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from mmdet3d.registry import DATASETS
from PIL import Image

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.apis.infer_options import (
    ground_truth_boxes,
    lower_score_thresholds,
    parse_cfg_options,
)
from t2r_plugin.cli import main
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from t2r_plugin.testing import load_config

CONFIG = str(config_file(DEMO_CONFIG))
CLASSES = ('Pedestrian', 'Cyclist', 'Car')


def infer_args(checkpoint, frame):
    return ['infer', CONFIG, checkpoint, '--points', frame['points'], '--prompt', 'the car']


def infer(checkpoint, frame, out: Path, *extra):
    args = infer_args(checkpoint, frame)
    assert main(args + ['--json', str(out), *extra]) == 0
    return json.loads(out.read_text())[0]


def test_cfg_options_are_read_as_mmdet3d_tools_read_them():
    assert parse_cfg_options(['a.b=1', 'c=0.5', 'd=[1,2]', 'e=True', 'f=x', 'g=None']) == dict(
        {'a.b': 1, 'c': 0.5, 'd': [1, 2], 'e': True, 'f': 'x', 'g': None}
    )
    with pytest.raises(ValueError, match="--cfg-options 'nokey': expected KEY=VALUE"):
        parse_cfg_options(['nokey'])


def test_only_thresholds_above_the_request_are_lowered():
    model = load_config(CONFIG).model
    assert lower_score_thresholds(model, 0.02) == {
        'model.pts_bbox_head.bbox_coder.score_threshold': 0.1,
        'model.test_cfg.pts.score_threshold': 0.1,
    }
    assert model.test_cfg.pts.score_threshold == model.pts_bbox_head.bbox_coder.score_threshold
    assert lower_score_thresholds(model, 0.5) == {}  # never raised
    assert model.test_cfg.pts.score_threshold == 0.02


def test_score_thr_below_the_models_own_reaches_the_model(
    low_score_checkpoint, frame, tmp_path, capsys
):
    default = infer(low_score_checkpoint, frame, tmp_path / 'default.json')
    assert default['scores_3d'] == []  # the model's 0.1 drops every box
    low = infer(low_score_checkpoint, frame, tmp_path / 'low.json', '--score-thr', '0.02')
    assert low['scores_3d'] and all(0.02 <= s < 0.1 for s in low['scores_3d'])
    assert (
        'model.test_cfg.pts.score_threshold: 0.1 -> 0.02 (--score-thr)' in capsys.readouterr().out
    )


def test_cfg_options_reach_the_model(low_score_checkpoint, frame, tmp_path):
    low = ['--score-thr', '0.02']
    full = infer(low_score_checkpoint, frame, tmp_path / 'full.json', *low)
    capped = infer(
        low_score_checkpoint, frame, tmp_path / 'capped.json', *low, '--cfg-options',
        'model.test_cfg.pts.post_max_size=1',
    )  # fmt: skip
    assert len(full['scores_3d']) > 3 >= len(capped['scores_3d']) > 0  # one per head task
    args = ['infer', CONFIG, low_score_checkpoint, '--points', frame['points'], '--prompt', 'a']
    assert main([*args, '--cfg-options', 'oops']) == 2


def test_ground_truth_boxes_are_the_datasets(frame, synthetic_set, mmdet3d_scope):
    infos = []
    for split in ('train', 'val'):  # the frame's split (the test split has no labels)
        ann_file = synthetic_set.release_infos[split]
        dataset = DATASETS.build(
            dict(
                type='Talk2RadarDataset',
                data_root=synthetic_set.root,
                ann_file=ann_file,
                pipeline=[],
                filter_empty_gt=False,
            )
        )
        infos += [
            dataset.get_data_info(i)
            for i in range(len(dataset))
            if dataset.get_data_info(i)['frame_id'] == frame['id']
        ]
    (info,) = infos
    want = info['ann_info']['gt_bboxes_3d'].tensor.numpy()
    boxes, labels, left_out = ground_truth_boxes(frame['labels'], frame['calib'], CLASSES)
    np.testing.assert_allclose(np.array(boxes).reshape(-1, 7), want, atol=1e-4)
    assert labels == info['ann_info']['gt_labels_3d'].tolist() and left_out == 0


def test_labels_are_drawn_as_the_frames_objects(low_score_checkpoint, frame, tmp_path, capsys):
    # a label file does not say which objects a prompt means: they are the frame's objects,
    # not each prompt's ground truth (without a prompt, configs/vod/: the ground truth)
    base = ['--score-thr', '0.02', '--calib', frame['calib']]
    infer(
        low_score_checkpoint,
        frame,
        tmp_path / 'a.json',
        *base,
        '--show',
        str(tmp_path / 'plain.png'),
    )
    infer(
        low_score_checkpoint, frame, tmp_path / 'b.json', *base, '--show', str(tmp_path / 'gt.png'),
        '--labels', frame['labels'],
    )  # fmt: skip
    n = len(Path(frame['labels']).read_text().splitlines())
    out = capsys.readouterr().out
    assert f"the frame's objects: {n} boxes from {frame['labels']}" in out
    assert 'ground truth' not in out
    plain = np.asarray(Image.open(tmp_path / 'plain.png'))
    with_gt = np.asarray(Image.open(tmp_path / 'gt.png'))
    assert plain.shape == with_gt.shape and (plain != with_gt).any()
    assert 'gt_bboxes_3d' not in json.loads((tmp_path / 'b.json').read_text())[0]


def test_labels_need_the_calibration_and_a_picture(low_score_checkpoint, frame, tmp_path, capsys):
    args = infer_args(low_score_checkpoint, frame)
    assert main(args + ['--labels', frame['labels'], '--show', str(tmp_path / 'x.png')]) == 2
    assert 'need --calib' in capsys.readouterr().err
    assert main(args + ['--labels', frame['labels'], '--calib', frame['calib']]) == 2
    assert 'only --show and --html draw them' in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
