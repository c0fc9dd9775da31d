"""Synthetic Talk2Radar fixtures, generated on the fly (shared per test session)."""
import os.path as osp

import pytest

SEED = 3
NUM_FRAMES = 12
SENSOR = 'radar_5frames'


@pytest.fixture(scope='session')
def synth_root(tmp_path_factory):
    """A 12-frame synthetic dataset (read-only for tests: copy it before corrupting)."""
    from t2r_plugin.datasets.synthetic import generate_dataset
    root = str(tmp_path_factory.mktemp('t2r_synth'))
    generate_dataset(root, NUM_FRAMES, seed=SEED, sensor=SENSOR)
    return root


@pytest.fixture(scope='session')
def synth_infos(synth_root, tmp_path_factory):
    """Info files of ``synth_root`` written by the real converter: {split: pkl path}."""
    from t2r_plugin.datasets.converter import create_info_files
    out = str(tmp_path_factory.mktemp('t2r_infos'))
    return create_info_files(synth_root, SENSOR, out)


@pytest.fixture
def small_root(tmp_path):
    """A fresh 4-frame synthetic dataset that a test may corrupt."""
    from t2r_plugin.datasets.synthetic import generate_dataset
    root = str(tmp_path / 'data')
    generate_dataset(root, 4, seed=11, sensor=SENSOR)
    return root


@pytest.fixture(scope='session')
def synth_meta():
    """How ``synth_root`` was made: seed, frames, sensor."""
    return dict(seed=SEED, frames=NUM_FRAMES, sensor=SENSOR)


@pytest.fixture(scope='session')
def frame_dir():
    """``frame_dir(root, 'calib')`` -> ``<root>/radar_5frames/training/calib``."""
    return lambda root, kind: osp.join(root, SENSOR, 'training', kind)
