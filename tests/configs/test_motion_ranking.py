"""benchmarks/motion_ranking.py: pair and best-object accuracy, the linear ceiling's fit, and
the command line's check of the wider ceiling's windows."""

import math

import numpy as np
import pytest

from tests.configs._benchmarks import load_benchmark


@pytest.fixture(scope='module')
def bench():
    return load_benchmark('motion_ranking')


def test_pair_accuracy_counts_referent_over_other_pairs(bench):
    records = [
        ('approaching', [0], {0: 2.0, 1: 1.0, 2: 3.0}),  # 1 of 2 pairs right
        ('approaching', [0, 1], {0: 1.0, 1: 0.5, 2: 0.0}),  # 2 of 2
        ('crossing', [0], {0: 1.0}),  # no other object: no pair
    ]
    acc = bench.pair_accuracy(records)
    assert acc['approaching'] == (0.75, 4)
    assert math.isnan(acc['crossing'][0]) and acc['crossing'][1] == 0


def test_best_object_accuracy_asks_a_referent_to_beat_every_other_object(bench):
    records = [
        ('approaching', [0], {0: 2.0, 1: 1.0, 2: 3.0}),  # pairs 1 of 2, best object wrong
        ('approaching', [0, 1], {0: 0.5, 1: 1.0, 2: 0.0}),  # best object a referent
        ('approaching', [0], {0: 4.0, 1: 1.0, 2: 3.0, 3: 0.0}),  # right
        ('crossing', [0], {0: 1.0}),  # no other object: not counted
        ('crossing', [5], {0: 1.0, 1: 2.0}),  # its referent off the map: not counted
    ]
    acc = bench.top1_accuracy(records)
    assert acc['approaching'] == (2 / 3, 3)
    assert math.isnan(acc['crossing'][0]) and acc['crossing'][1] == 0
    # stricter than the pairs: 6 of 7 pairs right, 2 of 3 prompts
    assert bench.pair_accuracy(records)['approaching'] == (6 / 7, 7)


def test_the_linear_ceiling_separates_a_separable_channel(bench):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 3)) * np.array([1.0, 10.0, 0.1])
    y = x[:, 1] > 2.0  # decided by the second channel alone, whatever its scale
    score = bench.fit_logistic(x, y)
    s = np.array([score(row) for row in x])
    assert np.mean((s > 0) == y) > 0.98
    # without that channel the same scorer is no better than the base rate
    blind = np.array([score(row * np.array([1.0, 0.0, 1.0])) for row in x])
    assert np.mean((blind > 0) == y) < 0.9


@pytest.mark.parametrize(
    'options, message',
    [
        (['--ceiling-kernels', '5', '4'], '--ceiling-kernels: odd window sizes >= 1, got [5, 4]'),
        (
            ['--ceiling-motion-map', 'doppler_profile=True', 'profile_ridge=0'],
            '--ceiling-motion-map: radar_motion_map: profile_ridge must be positive',
        ),
        (['--ceiling-motion-map', 'windows=3'], "unexpected keyword argument 'windows'"),
    ],
)
def test_bad_ceiling_options_are_refused_before_anything_loads(
    bench, tmp_path, capsys, options, message
):
    # the run folder is empty: had the options not been checked first, the run's missing
    # config would be the error
    with pytest.raises(SystemExit) as exit_:
        bench.main([str(tmp_path), str(tmp_path), *options])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def test_the_mlp_ceiling_selects_a_band_that_no_linear_read_out_can(bench):
    """'Crossing' lies between 'stationary' and a radial mover on the Doppler channels: a band
    of one channel. The network's read-out selects it, the regression's cannot."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-3.0, 3.0, size=(400, 2))
    y = np.abs(x[:, 0]) < 1.0  # a third of the rows
    net = bench.fit_mlp(x, y)
    assert np.mean((np.array([net(row) for row in x]) > 0) == y) > 0.95
    linear = bench.fit_logistic(x, y)
    assert np.mean((np.array([linear(row) for row in x]) > 0) == y) < 0.75
