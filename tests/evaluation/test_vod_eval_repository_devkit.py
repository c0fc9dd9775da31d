"""``devkit='repository'`` equals the VoD devkit's repository version; ``'pypi-1.0.3'`` is not it.

The expected figures were computed by the devkit's repository itself
(github.com/tudelft-iv/view-of-delft-dataset at the commit stored in the JSON, run, not
copied) on the fixtures of ``repository_devkit_figures.py`` (``random_label_frames`` with the
stored arguments), with the command stored in ``data/vod_devkit_repository.json``:

    PYTHONPATH=<devkit checkout>:$PWD python \\
        tests/evaluation/repository_devkit_figures.py <devkit checkout>

The installed PyPI devkit (vod-tudelft 1.0.3, with its +0.01 offsets) is compared with
``devkit='pypi-1.0.3'`` in ``test_vod_eval_vs_devkit.py``.
"""

import json
import math
from pathlib import Path

import pytest

from t2r_plugin.cli import main
from t2r_plugin.evaluation.functional.vod_eval import (
    ALL_METRICS,
    DEVKITS,
    evaluate_annotations,
    evaluate_label_folders,
)
from t2r_plugin.testing import random_label_frames, write_label_folders

EXPECTED = json.loads((Path(__file__).parent / 'data' / 'vod_devkit_repository.json').read_text())


def differing(ours, expected, tol=0.01):
    return {
        k: (ours[k], v)
        for k, v in expected.items()
        if not ((math.isnan(v) and math.isnan(ours[k])) or abs(ours[k] - v) <= tol)
    }


@pytest.mark.parametrize('case', sorted(EXPECTED['figures']))
def test_repository_variant_equals_the_repository_devkit(tmp_path, case):
    frames = random_label_frames(**EXPECTED['cases'][case])
    gt_dir, pred_dir = write_label_folders(str(tmp_path), frames)
    expected = EXPECTED['figures'][case]
    assert len(expected) == 2 * 3 * 4 * 2  # areas x classes x metrics x recall points
    ours = evaluate_label_folders(gt_dir, pred_dir, metrics=ALL_METRICS)  # the default
    assert not differing(ours, expected), differing(ours, expected)


def test_the_pypi_offsets_change_figures_of_the_repository_devkit(tmp_path):
    """On the first fixture the +0.01 offsets move figures: the variants are not the same."""
    frames = random_label_frames(**EXPECTED['cases']['seed0_60frames'])
    gt_dir, pred_dir = write_label_folders(str(tmp_path), frames)
    pypi = evaluate_label_folders(gt_dir, pred_dir, metrics=ALL_METRICS, devkit='pypi-1.0.3')
    assert differing(pypi, EXPECTED['figures']['seed0_60frames'])


def test_the_option_has_one_name_everywhere(tmp_path, capsys):
    from t2r_plugin.cli import build_parser

    frames = random_label_frames(**EXPECTED['cases']['seed0_60frames'])
    gt_dir, pred_dir = write_label_folders(str(tmp_path), frames)
    outs = {}
    for devkit in DEVKITS:
        out = tmp_path / f'{devkit}.json'
        args = ['eval', '--gt-labels', gt_dir, '--pred-labels', pred_dir, '--json', str(out)]
        assert main([*args, '--devkit', devkit]) == 0
        outs[devkit] = json.loads(out.read_text())
    default = tmp_path / 'default.json'
    assert (
        main(['eval', '--gt-labels', gt_dir, '--pred-labels', pred_dir, '--json', str(default)])
        == 0
    )
    assert json.loads(default.read_text()) == outs['repository']
    assert outs['repository'] != outs['pypi-1.0.3']
    capsys.readouterr()
    eval_parser = build_parser()._subparsers._group_actions[0].choices['eval']
    devkit_action = [a for a in eval_parser._actions if a.dest == 'devkit'][0]
    assert tuple(devkit_action.choices) == DEVKITS
    with pytest.raises(ValueError, match='devkit must be one of'):
        evaluate_annotations([], [], devkit='github')
    with pytest.raises(SystemExit):
        main(['eval', '--gt-labels', gt_dir, '--pred-labels', pred_dir, '--devkit', 'pypi'])


def test_metrics_take_the_option(synthetic_set):
    from mmdet3d.registry import METRICS

    import t2r_plugin.registration  # noqa: F401

    for name in ('Talk2RadarMetric', 'VoDMetric'):
        assert METRICS.build(dict(type=name)).devkit == 'repository'
        assert METRICS.build(dict(type=name, devkit='pypi-1.0.3')).devkit == 'pypi-1.0.3'
        with pytest.raises(ValueError, match='devkit must be one of'):
            METRICS.build(dict(type=name, devkit='1.0.3'))
