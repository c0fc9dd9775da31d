"""Fixtures of the hardening tests: the demo model's checkpoints, good and hostile."""

import os
import pickle
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope='session')
def demo_config() -> str:
    from t2r_plugin.config_files import DEMO_CONFIG, config_file

    return str(config_file(DEMO_CONFIG))


@pytest.fixture(scope='session')
def checkpoints(tmp_path_factory, demo_config) -> dict:
    """Checkpoints saved the way mmengine's Runner saves them (``save_checkpoint``).

    ``full``: the demo T-RadarNet's own state dict; ``with_encoder`` / ``no_encoder``: with
    and without the frozen text encoder's weights (both load); ``text_blind``: the
    text-blind twin's (no fusion weights); ``empty``: an empty state_dict; ``random``,
    ``truncated``, ``empty_file``, ``refused`` (a pickled ``os.system`` call),
    ``raw_pickle``: unreadable files.
    """
    import torch
    from mmdet3d.registry import MODELS
    from mmengine.config import Config
    from mmengine.registry import init_default_scope
    from mmengine.runner.checkpoint import save_checkpoint, weights_to_cpu

    import t2r_plugin.registration  # noqa: F401
    from t2r_plugin.demo import text_blind

    root = tmp_path_factory.mktemp('checkpoints')
    init_default_scope('mmdet3d')
    cfg = Config.fromfile(demo_config)
    torch.manual_seed(0)
    full = MODELS.build(cfg.model)
    full.init_weights()
    blind = MODELS.build(text_blind(cfg.model))
    blind.init_weights()
    meta = dict(epoch=np.int64(1), iter=np.int64(10), seed=0)
    state = weights_to_cpu(full.state_dict())
    out = {}

    def save(name, state_dict):
        out[name] = str(root / f'{name}.pth')
        save_checkpoint(dict(meta=meta, state_dict=state_dict), out[name])

    encoder = {
        f'text_encoder.encoder.{k}': v for k, v in full.text_encoder.encoder.state_dict().items()
    }
    save('full', state)  # as the model saves itself (a frozen encoder may be left out)
    save('with_encoder', {**state, **encoder})  # as checkpoints saved before left it in
    save(
        'no_encoder', {k: v for k, v in state.items() if not k.startswith('text_encoder.encoder.')}
    )
    save('text_blind', weights_to_cpu(blind.state_dict()))
    save('empty', {})
    with open(out['full'], 'rb') as f:
        good = f.read()
    for name, data in (
        ('random', np.random.default_rng(0).bytes(4096)),
        ('truncated', good[: len(good) // 2]),
        ('empty_file', b''),
        ('raw_pickle', pickle.dumps({'state_dict': {}}, protocol=4)),
    ):
        out[name] = str(root / f'{name}.pth')
        Path(out[name]).write_bytes(data)

    class _System:
        def __reduce__(self):
            return os.system, (f'touch {root / "marker"}',)

    out['refused'] = str(root / 'refused.pth')
    torch.save(dict(state_dict=dict(x=_System())), out['refused'])
    out['marker'] = str(root / 'marker')
    return out


@pytest.fixture(scope='session')
def radar_frame(synthetic_set) -> dict:
    """A real radar frame of the shared set: its point file and calibration."""
    velodyne = Path(synthetic_set.frame_dir('velodyne'))
    first = sorted(velodyne.iterdir())[0]
    calib = Path(synthetic_set.frame_dir('calib')) / (first.stem + '.txt')
    return dict(points=str(first), calib=str(calib))


def pytest_terminal_summary(terminalreporter):
    """Print the hostile-input probe's tally (and write it to $T2R_PROBE_REPORT as JSON)."""
    import json

    from .probe_helpers import PROBE_OUTCOMES, probe_tally

    if not PROBE_OUTCOMES:
        return
    tally = probe_tally(PROBE_OUTCOMES)
    terminalreporter.write_sep('-', 'hardening probe')
    terminalreporter.write_line(
        f'{tally["cases"]} cases: ' + ', '.join(f'{n} {k}' for k, n in tally['by_class'].items())
    )
    for surface, counts in tally['by_surface'].items():
        terminalreporter.write_line(
            f'  {surface:<12} ' + ', '.join(f'{n} {k}' for k, n in sorted(counts.items()))
        )
    report = os.environ.get('T2R_PROBE_REPORT')
    if report:
        with open(report, 'w') as f:
            json.dump(dict(tally, outcomes=PROBE_OUTCOMES), f, indent=2)


# --------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope='module')
def pristine(tmp_path_factory):
    """A 6-frame synthetic set and its info files (never changed: each case copies them)."""
    from t2r_plugin.datasets.synthetic import generate_dataset
    from t2r_plugin.datasets.vod_converter import create_info_files

    base = tmp_path_factory.mktemp('probe')
    generate_dataset(str(base / 'data'), num_frames=6, seed=3)
    create_info_files(str(base / 'data'), 'radar_5frames', str(base / 'infos'))
    return base / 'data', base / 'infos'
