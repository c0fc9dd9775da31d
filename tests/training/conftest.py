"""Fixtures of the training tests: one synthetic Talk2Radar set per test session."""
from pathlib import Path

import pytest

from tests.training.train_setup import make_synthetic_root


@pytest.fixture(scope='session')
def synthetic_root(tmp_path_factory) -> Path:
    """24 synthetic frames, one prompt each (14 training samples), with their info files."""
    return make_synthetic_root(tmp_path_factory.mktemp('t2r_synth'), num_frames=24)
