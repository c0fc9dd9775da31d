"""Short runs of the shipped configs: the epoch-based recipe of docs/training.md trains, and a
loop key the config's loop does not take fails at once, in one line naming the keys it takes.

The recipe is read from docs/training.md ("Short runs"), so the docs' line is what runs.
"""

import shlex
import uuid
from pathlib import Path

import pytest
from mmengine.config import Config, DictAction
from mmengine.registry import RUNNERS

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from t2r_plugin.testing import single_thread

REPO = Path(__file__).resolve().parents[2]
TRAINING_DOC = REPO / 'docs' / 'training.md'
EPOCH_CONFIG = (
    REPO / 'configs/text_conditioned/pointpillars_hv_secfpn_ggf_minilm_4xb4-cosine-80e_'
    'talk2radar-radar5.py'
)
#: Every shipped config file that trains (not the bases).
SHIPPED = sorted(
    p
    for folder in ('configs', 'projects')
    for p in (REPO / folder).rglob('*.py')
    if '_base_' not in p.parts and p.parent.name != 'ggf_detector' and 'configs' in p.parts
)


def read(path):
    # values only: the CenterFormer configs' imports need mmdet3d's source checkout
    return Config.fromfile(str(path), import_custom_modules=False)


def docs_short_run():
    """``(config path, {key: value})`` of the epoch-based ``mim train`` line of training.md."""
    text = TRAINING_DOC.read_text()
    section = text[text.index('**Short runs.**') :]
    block = section.split('```bash\n', 1)[1].split('```', 1)[0].replace('\\\n', ' ')
    line = [x for x in block.splitlines() if x.startswith('mim train')][0]
    words = shlex.split(line)
    options = words[words.index('--cfg-options') + 1 :]
    parsed = {}
    for opt in options:
        key, value = opt.split('=', 1)
        parsed[key] = DictAction._parse_iterable(value)
    return REPO / words[3], parsed


def build(path, options, tmp_path):
    cfg = Config.fromfile(str(path))
    cfg.merge_from_dict(options)
    cfg.work_dir = str(tmp_path / 'work')
    cfg.experiment_name = f'loop_{uuid.uuid4().hex[:8]}'
    return cfg


def test_docs_recipe_is_for_the_shipped_epoch_config():
    path, options = docs_short_run()
    assert path == EPOCH_CONFIG
    assert options['train_cfg.max_epochs'] == 1
    assert options['train_dataloader.dataset.indices'] == 2


@pytest.mark.slow
def test_epoch_based_short_run_of_the_docs_trains(synthetic_set, tmp_path):
    path, options = docs_short_run()
    options = dict(options, data_root=synthetic_set.root, **{'val_dataloader.dataset.indices': 2})
    cfg = build(path, options, tmp_path)
    cfg.visualizer.pop('name', None)
    with single_thread():
        runner = RUNNERS.build(cfg)
        runner.train()
    assert runner.epoch == 1 and runner.iter == 1  # 2 samples, batch 4: one iteration
    assert (tmp_path / 'work' / 'epoch_1.pth').is_file()
    assert len(runner.train_dataloader.dataset) == 2


@pytest.mark.parametrize(
    'config, key, loop',
    [
        (EPOCH_CONFIG, 'train_cfg.max_iters', 'EpochBasedTrainLoop'),
        (config_file(DEMO_CONFIG), 'train_cfg.max_epochs', 'IterBasedTrainLoop'),
        (EPOCH_CONFIG, 'val_cfg.interval', 'ValLoop'),
        (EPOCH_CONFIG, 'test_cfg.max_iters', 'TestLoop'),
    ],
)
def test_a_key_the_loop_does_not_take_fails_before_anything_is_built(
    synthetic_set, tmp_path, config, key, loop
):
    cfg = build(config, {'data_root': synthetic_set.root, key: 20}, tmp_path)
    with pytest.raises(ValueError) as err:
        RUNNERS.build(cfg)
    message = str(err.value)
    assert '\n' not in message
    section, name = key.split('.')
    assert message.startswith(f'{section}: {loop} takes no {name}; its keys are type')
    if loop == 'EpochBasedTrainLoop':
        assert 'max_epochs' in message
        assert message.endswith(
            'use train_cfg.max_epochs=1 train_dataloader.dataset.indices=N (docs/training.md)'
        )
    if loop == 'IterBasedTrainLoop':
        assert 'max_iters' in message and 'indices' not in message
    assert not (tmp_path / 'work').exists()  # nothing was built, not even the work dir


def test_the_loop_keys_of_every_shipped_config_are_accepted(tmp_path):
    """The check refuses nothing that a shipped config sets (its loops as shipped)."""
    from t2r_plugin.engine.runner import check_loop_keys

    for path in SHIPPED:
        check_loop_keys(read(path))


def test_every_shipped_training_config_is_epoch_based_but_the_demo_and_uses_gloo():
    """What docs/training.md says: shipped configs are epoch-based (the demo config iteration
    based) and none sets nccl."""
    assert SHIPPED
    for path in SHIPPED:
        cfg = read(path)
        loop = cfg.train_cfg.get('type')
        expected = 'IterBasedTrainLoop' if 'demo' in path.parts else 'EpochBasedTrainLoop'
        assert loop == expected, path
        assert cfg.env_cfg.dist_cfg.backend == 'gloo', path
