"""``Talk2RadarRunner``: mmengine's ``Runner`` with one key for the data root.

mmengine evaluates a config's bases before ``--cfg-options`` are merged, so a path derived from
``data_root`` in a base does not follow ``--cfg-options data_root=DIR``. The Talk2Radar dataset
base therefore derives nothing from it: its loaders' datasets carry ``ann_file`` relative to
the data root and no ``data_root`` of their own, the evaluators no ``ann_file`` (the metric
evaluates the info file of the dataset it is given, see ``BaseVoDMetric``), and this runner,
selected by ``runner_type = 'Talk2RadarRunner'`` in that base, gives every loader's dataset
that sets no ``data_root`` the config's top-level ``data_root`` before anything is built. A
``data_root`` set on a loader's dataset still wins.

``runner_type`` is honoured by mmdet3d's ``tools/train.py`` and ``tools/test.py`` (so by
``mim train`` / ``mim test``) and by mmengine's ``RUNNERS.build(cfg)``; plain
``Runner.from_cfg(cfg)`` ignores it, and then a dataset without a ``data_root`` reports which
info file it could not find (call ``RUNNERS.build(cfg)`` or ``Talk2RadarRunner.from_cfg``).

Before training, validating or testing, the runner checks that the info files of the loaders
it is about to use exist, and names the config key and the path when one does not.
"""

from __future__ import annotations

import copy
import os.path as osp
from typing import Iterator, List, Sequence, Tuple

from mmengine.config import Config
from mmengine.registry import RUNNERS
from mmengine.runner import Runner

from t2r_plugin.errors import InvalidInputError

#: The loaders whose datasets receive the top-level ``data_root``.
LOADER_KEYS = ('train_dataloader', 'val_dataloader', 'test_dataloader')


def leaf_datasets(dataset_cfg, key: str) -> Iterator[Tuple[str, dict]]:
    """The dataset configs inside a loader's ``dataset``, through dataset wrappers.

    Wrappers (``RepeatDataset``, ``ClassBalancedDataset``, ``CBGSDataset``: ``dataset``;
    ``ConcatDataset``: ``datasets``) are descended; anything else is a leaf.

    Args:
        dataset_cfg: A loader's ``dataset`` config (a dict; other values yield nothing).
        key: Its config key, e.g. ``'train_dataloader.dataset'``.

    Yields:
        ``(config key, dataset config)`` of every leaf dataset, the dicts themselves (so
        that a caller may change them in place).
    """
    if not isinstance(dataset_cfg, dict):
        return
    if isinstance(dataset_cfg.get('dataset'), dict):
        yield from leaf_datasets(dataset_cfg['dataset'], f'{key}.dataset')
    elif isinstance(dataset_cfg.get('datasets'), (list, tuple)):
        for i, child in enumerate(dataset_cfg['datasets']):
            yield from leaf_datasets(child, f'{key}.datasets[{i}]')
    else:
        yield key, dataset_cfg


def apply_data_root(cfg: Config) -> List[str]:
    """Give every loader's dataset that sets no ``data_root`` the top-level ``data_root``.

    Args:
        cfg: The merged config (changed in place). Nothing happens without a top-level
            ``data_root``.

    Returns:
        The config keys of the datasets that received it, e.g.
        ``['train_dataloader.dataset', ...]``.
    """
    data_root = cfg.get('data_root')
    if data_root is None:
        return []
    given = []
    for loader_key in LOADER_KEYS:
        loader = cfg.get(loader_key)
        if not isinstance(loader, dict):
            continue
        for key, dataset in leaf_datasets(loader.get('dataset'), f'{loader_key}.dataset'):
            if 'data_root' not in dataset:
                dataset['data_root'] = data_root
                given.append(key)
    return given


def missing_info_files(loaders: Sequence[Tuple[str, object]], from_top: Sequence[str] = ()):
    """A message for every local info file of ``loaders`` that does not exist.

    Args:
        loaders: ``(config key, loader config)`` pairs; loaders that are not dicts (already
            built) are skipped.
        from_top: Dataset keys whose ``data_root`` is the config's top-level one.

    Returns:
        One message per missing file, naming the config key, the path and how it was made.
    """
    problems = []
    for loader_key, loader in loaders:
        if not isinstance(loader, dict):
            continue
        for key, dataset in leaf_datasets(loader.get('dataset'), f'{loader_key}.dataset'):
            ann_file = dataset.get('ann_file')
            if not isinstance(ann_file, str) or not ann_file or dataset.get('backend_args'):
                continue
            if '://' in ann_file:
                continue
            data_root = dataset.get('data_root')
            path = ann_file if data_root is None else osp.join(str(data_root), ann_file)
            if osp.isfile(path):
                continue
            origin = ' (the top-level data_root)' if key in from_top else ''
            problems.append(
                f'{key}: info file {path} not found (data_root {data_root!r}{origin}, '
                f'ann_file {ann_file!r})'
            )
    return problems


@RUNNERS.register_module()
class Talk2RadarRunner(Runner):
    """mmengine's ``Runner`` that passes the top-level ``data_root`` to the loaders' datasets.

    Registered in mmengine's root ``RUNNERS``, where mmdet3d's tools and ``RUNNERS.build``
    look before any default scope is set. Configs select it with
    ``runner_type = 'Talk2RadarRunner'`` (the Talk2Radar dataset base does); see the module
    docstring for what it changes. Everything else is mmengine's ``Runner``.
    """

    _data_root_keys: Sequence[str] = ()

    @classmethod
    def from_cfg(cls, cfg: Config) -> 'Talk2RadarRunner':
        """Build the runner from a merged config, after :func:`apply_data_root`.

        Args:
            cfg: The config (not changed).

        Returns:
            The runner.
        """
        cfg = copy.deepcopy(cfg)
        keys = apply_data_root(cfg)
        runner = super().from_cfg(cfg)
        runner._data_root_keys = tuple(keys)
        return runner

    def _check_info_files(self, names: Sequence[str]) -> None:
        """Raise for every missing info file of the named loaders (``train``, ``val``...)."""
        loaders = [(f'{n}_dataloader', getattr(self, f'_{n}_dataloader', None)) for n in names]
        problems = missing_info_files(loaders, self._data_root_keys)
        if problems:
            raise InvalidInputError(
                '; '.join(problems) + '. Point the config at the data with `--cfg-options '
                'data_root=DIR` (configs/README.md), or write the info files with '
                '`t2r create-data`.'
            )

    def train(self):
        """Check the training (and validation) info files, then train (mmengine)."""
        names = ['train']
        if self._val_loop is not None:
            names.append('val')
        self._check_info_files(names)
        return super().train()

    def val(self) -> dict:
        """Check the validation info files, then validate (mmengine)."""
        self._check_info_files(['val'])
        return super().val()

    def test(self) -> dict:
        """Check the test info files, then test (mmengine)."""
        self._check_info_files(['test'])
        return super().test()
