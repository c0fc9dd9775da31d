"""Our VoD evaluation equals the official devkit (vod-tudelft) on randomised label folders.

The devkit installed in the test run (PyPI ``vod-tudelft`` 1.0.3) runs for real on the same
files, against ``devkit='pypi-1.0.3'``. Its public entry point returns the 11-point
figures; the 2D AP and the 40-point figures it computes alongside are captured from its
``do_eval`` (:func:`t2r_plugin.testing.run_vod_devkit`).
"""

import math

import numpy as np
import pytest

from t2r_plugin.evaluation.functional.vod_eval import ALL_METRICS, evaluate_label_folders
from t2r_plugin.testing import random_label_frames, run_vod_devkit, write_label_folders


def run_devkit(gt_dir, pred_dir):
    """Every figure of ``vod.evaluation.Evaluation`` on the folders, in our keys."""
    pytest.importorskip('vod.evaluation.kitti_official_evaluate')
    return run_vod_devkit(gt_dir, pred_dir)


def assert_same(ours, devkit, tol=0.01):
    bad = {
        k: (ours[k], v)
        for k, v in devkit.items()
        if not ((math.isnan(v) and math.isnan(ours[k])) or abs(ours[k] - v) <= tol)
    }
    assert not bad, f'figures differing from the devkit (ours, devkit): {bad}'


@pytest.mark.parametrize(
    'seed,num_frames,wrong_class,small,duplicate',
    [
        (0, 60, 0.1, 0.08, 0.2),
        (1, 60, 0.1, 0.08, 0.2),
        (2, 40, 0.1, 0.08, 0.2),
        # many overlapping detections of the wrong class under 40 px: the devkit ignores small boxes
        # before testing the class, so they can take ground truth of any class
        (3, 60, 0.5, 0.5, 0.8),
    ],
)
def test_equals_official_devkit(tmp_path, seed, num_frames, wrong_class, small, duplicate):
    frames = random_label_frames(seed, num_frames, wrong_class, small, duplicate)
    gt_dir, pred_dir = write_label_folders(str(tmp_path), frames)
    devkit = run_devkit(gt_dir, pred_dir)
    ours = evaluate_label_folders(gt_dir, pred_dir, metrics=ALL_METRICS, devkit='pypi-1.0.3')
    assert_same(ours, devkit)
    # the fixture is not trivial: something is detected and something is missed
    values = np.array(list(devkit.values()))
    assert ((values > 1) & (values < 99)).sum() > len(values) // 2
    assert ours['EAA/Car_num_gt'] > ours['DCA/Car_num_gt'] > 0


def test_equals_devkit_with_unknown_names_and_one_class_only(tmp_path):
    """Unknown class names and folders holding only cars behave exactly like the devkit."""
    frames = random_label_frames(7, 30)
    renamed = []
    for gt_lines, dt_lines in frames:
        gt_lines = [
            line.replace('truck', 'Bus', 1) if line.startswith('truck') else line
            for line in gt_lines
        ]
        dt_lines = [line for line in dt_lines if line.startswith(('Car', 'truck'))]
        dt_lines = [line.replace('truck', 'Lorry', 1) for line in dt_lines]
        renamed.append((gt_lines, dt_lines))
    gt_dir, pred_dir = write_label_folders(str(tmp_path), renamed)
    devkit = run_devkit(gt_dir, pred_dir)
    with pytest.warns(UserWarning, match='unknown to the VoD benchmark'):
        ours = evaluate_label_folders(gt_dir, pred_dir, metrics=ALL_METRICS, devkit='pypi-1.0.3')
    assert_same(ours, devkit)
    assert ours['num_unknown_pred_names'] > 0
