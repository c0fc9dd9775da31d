"""Shared pytest setup: offline Hugging Face, deterministic seeds, and the synthetic
Talk2Radar sets of the test session.

Both sets are laid out exactly as the Talk2Radar / VoD release is (each sensor folder with
``ImageSets/``, ``training/`` and ``testing/`` without ``label_2``, ``image_2`` JPEGs; see
``t2r_plugin.io.vod_release``):

* :func:`synthetic_set`: the radar_5frames folder and its info files, for most tests;
* :func:`release_root`: all five sensor folders of the same scenes with split files in both
  places (each sensor folder and the root), no info files: the tree a user downloads, for
  tests that convert it themselves (``t2r create-data --root <root> --out <tmp>``);
* :func:`talk2car_set`: a synthetic nuScenes root with Talk2Car command files
  (``t2r_plugin.datasets.synthetic.talk2car``) and its info files (:func:`talk2car_infos`,
  ``t2r create-data --dataset talk2car``, written into the root);
* :func:`vod_set`: the View-of-Delft layout without prompts (``t2r synth --no-prompts``:
  ``label_2`` with every object) of the same scenes as ``synthetic_set``, radar_5frames and
  lidar folders, with the radar's VoD info files (``t2r create-data --no-prompts``).

They are written once per session and are read-only for tests: a test that changes, adds or
removes a file under one fails at teardown with the paths it touched. Tests that corrupt data
take :func:`synthetic_set_copy`, a fresh copy of their own (or ``release_root.copy_to``).
"""

import os

os.environ.setdefault('HF_HUB_OFFLINE', '1')
os.environ.setdefault('TRANSFORMERS_OFFLINE', '1')
if os.environ.get('PYTEST_XDIST_WORKER'):
    # One math thread per xdist worker (`make test`: two workers on two cores), set before
    # torch is imported and inherited by the runs a test starts: a second OpenMP thread only
    # spin-waits for a core the other worker holds (t2r_plugin.testing.single_thread).
    os.environ.setdefault('OMP_NUM_THREADS', '1')
    os.environ.setdefault('MKL_NUM_THREADS', '1')

import pytest  # noqa: E402

from t2r_plugin.testing import (  # noqa: E402
    SyntheticSet,
    write_synthetic_set,
    write_tiny_albert,
    write_tiny_roberta,
)

#: 24 frames: 14 training, 4 validation and 6 test frames with 3 prompts each (72 samples in
#: the manifest infos, 14 training samples in the one-prompt-per-frame release infos); the
#: test frames are under testing/ and their infos carry prompts, no instances.
SYNTHETIC_SET = dict(num_frames=24, seed=0, prompts_per_frame=3, release_infos=True)
#: 16 frames (10 train, 2 val, 4 test) in every sensor folder of the release.
RELEASE_SENSORS = ('radar_5frames', 'radar', 'radar_3_scans', 'radar_5_scans', 'lidar')
RELEASE_ROOT = dict(
    num_frames=16, seed=1, sensors=RELEASE_SENSORS, root_imagesets=True, write_infos=False
)
#: 3 scenes (one per split) of 3 key frames with 2 commands each: 6 commands per split.
TALK2CAR_SET = dict(num_scenes=3, samples_per_scene=3, seed=3)
#: The scenes of SYNTHETIC_SET (same frames and seed) without prompts, radar and LiDAR.
VOD_SET = dict(num_frames=24, seed=0, sensors=('lidar',), prompts=False)


def pytest_collection_modifyitems(config, items):
    """Modules with slow tests first, then the others by their number of tests.

    ``make test`` hands whole modules to two xdist workers in this order
    (``--dist loadscope --no-loadscope-reorder``): a module of one long end-to-end run
    scheduled last (xdist's own order sorts modules by their number of tests only) kept one
    worker busy while the other had nothing left. The order within a module stays.
    """
    groups = {}
    for item in items:
        groups.setdefault(item.nodeid.split('::', 1)[0], []).append(item)

    def heavy_first(name):
        module = groups[name]
        return (not any(i.get_closest_marker('slow') for i in module), -len(module))

    items[:] = [item for name in sorted(groups, key=heavy_first) for item in groups[name]]


@pytest.fixture(autouse=True)
def _seed_everything():
    import torch

    torch.manual_seed(0)
    yield


@pytest.fixture(autouse=True)
def _restore_default_scope():
    """Each test starts with the default scope the one before it found.

    An mmengine ``Runner`` creates a ``DefaultScope`` instance (``'mmengine'`` for configs
    without ``default_scope``) that stays current after the run, so a later test's
    ``METRICS.build`` would look in mmengine's root registry: tests must not depend on order.
    """
    import sys

    scope_module = sys.modules.get('mmengine.registry.default_scope')
    before = set(scope_module.DefaultScope._instance_dict) if scope_module else set()
    yield
    scope_module = sys.modules.get('mmengine.registry.default_scope')
    if scope_module is not None:
        instances = scope_module.DefaultScope._instance_dict
        for name in [n for n in instances if n not in before]:
            del instances[name]


@pytest.fixture
def mmdet3d_scope():
    """mmdet3d as the default scope, as a runner sets it from a config's ``default_scope``.

    Nested builds (a dataset's pipeline, a model's data preprocessor) resolve their type names
    in the default scope; ``_restore_default_scope`` drops it after the test.
    """
    from mmengine.registry import init_default_scope

    init_default_scope('mmdet3d')


@pytest.fixture(scope='session')
def talk2car_set(tmp_path_factory):
    """The session's synthetic Talk2Car set (nuScenes tables, sweeps, command files); read-only."""
    from t2r_plugin.datasets.synthetic.talk2car import write_talk2car_set

    return write_talk2car_set(tmp_path_factory.mktemp('talk2car') / 'nuscenes', **TALK2CAR_SET)


@pytest.fixture(scope='session')
def talk2car_infos(talk2car_set):
    """``split -> info file`` of :func:`talk2car_set`, written into its root; read-only."""
    from t2r_plugin.datasets.talk2car_converter import create_talk2car_infos

    dataset = talk2car_set
    return create_talk2car_infos(dataset.root, dataset.commands_dir, dataset.root, dataset.version)


@pytest.fixture(scope='session')
def synthetic_set(tmp_path_factory) -> SyntheticSet:
    """The session's synthetic Talk2Radar set and its info files (read-only: see above)."""
    return write_synthetic_set(tmp_path_factory.mktemp('talk2radar'), **SYNTHETIC_SET)


@pytest.fixture(scope='session')
def tiny_albert(tmp_path_factory):
    """Folder of a tiny ALBERT (random weights, SentencePiece tokenizer trained on the spot):
    the paper's encoder family, offline; ``model_name_or_path`` of the paper configs in tests."""
    return write_tiny_albert(tmp_path_factory.mktemp('tiny_albert'))


@pytest.fixture(scope='session')
def tiny_roberta(tmp_path_factory):
    """Folder of a tiny RoBERTa (random weights, byte-level BPE trained on the spot)."""
    return write_tiny_roberta(tmp_path_factory.mktemp('tiny_roberta'))


@pytest.fixture(scope='session')
def release_root(tmp_path_factory) -> SyntheticSet:
    """The release tree of all five sensor folders, without info files (read-only: see above).

    ``.root`` is the dataset root, ``.sensors`` the folders; ``.split_file(split, sensor)``
    and ``.frame_dir(kind, part, sensor)`` name its files.
    """
    return write_synthetic_set(tmp_path_factory.mktemp('release'), **RELEASE_ROOT)


@pytest.fixture(scope='session')
def vod_set(tmp_path_factory) -> SyntheticSet:
    """The VoD layout (no prompts) of ``synthetic_set``'s scenes and its ``vod_infos_*.pkl``
    (radar_5frames; the lidar folder has no infos) (read-only: see above)."""
    return write_synthetic_set(tmp_path_factory.mktemp('vod'), **VOD_SET)


@pytest.fixture
def synthetic_set_copy(synthetic_set, tmp_path) -> SyntheticSet:
    """A fresh, writable copy of ``synthetic_set`` (info files written anew for the copy)."""
    return synthetic_set.copy_to(tmp_path / 'talk2radar')


@pytest.fixture(autouse=True)
def _synthetic_set_is_left_unchanged(request):
    """Fail a test that modified a shared set, naming what it changed."""
    names = [n for n in ('synthetic_set', 'release_root', 'vod_set') if n in request.fixturenames]
    shared = [request.getfixturevalue(n) for n in names]
    before = [s.fingerprint() for s in shared]
    yield
    for name, data, old in zip(names, shared, before, strict=True):
        new = data.fingerprint()
        if new != old:
            changed = sorted(p for p in old.keys() | new.keys() if old.get(p) != new.get(p))
            pytest.fail(
                f'the shared {name} is read-only (use a copy); this test changed '
                f'{changed[:10]} under {data.root}',
                pytrace=False,
            )
