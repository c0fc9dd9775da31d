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
it is about to use exist, and names the config key and the path when one does not. The config
it saves in the work dir is the one given (the top-level ``data_root`` only), so a saved config
follows ``--cfg-options data_root=NEW`` as the shipped ones do; a checkpoint under
``load_from`` / ``resume`` that cannot be read (truncated) is one line naming it.

When it is built, it checks the keys of ``train_cfg`` / ``val_cfg`` / ``test_cfg`` against the
arguments of the loop class they select, so that e.g. ``train_cfg.max_iters`` on an epoch-based
config fails at once with one line naming the keys that loop takes (mmengine would raise a
``TypeError`` only once the model and data are built and training starts).
"""

from __future__ import annotations

import contextlib
import copy
import inspect
import os.path as osp
import pickle
import zipfile
from typing import Iterator, List, Optional, Sequence, Tuple

from mmengine.config import Config
from mmengine.registry import LOOPS, RUNNERS, DefaultScope
from mmengine.runner import EpochBasedTrainLoop, IterBasedTrainLoop, Runner, TestLoop, ValLoop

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


def plugin_description() -> str:
    """``t2r-plugin <version> from <folder of the package>``: the copy of the plugin in use."""
    import t2r_plugin

    return f't2r-plugin {t2r_plugin.__version__} from {osp.dirname(t2r_plugin.__file__)}'


#: Loop config key -> (the loop mmengine builds without ``type``, what the runner passes itself).
_LOOP_KEYS = {
    'train_cfg': (None, ('runner', 'dataloader')),
    'val_cfg': (ValLoop, ('runner', 'dataloader', 'evaluator')),
    'test_cfg': (TestLoop, ('runner', 'dataloader', 'evaluator')),
}


def _loop_class(key: str, loop_cfg: dict, scope: Optional[str]):
    """The class a loop config selects, as mmengine's ``Runner.build_*_loop`` chooses it."""
    if 'type' not in loop_cfg:
        if key == 'train_cfg':
            return EpochBasedTrainLoop if loop_cfg.get('by_epoch', True) else IterBasedTrainLoop
        return _LOOP_KEYS[key][0]
    loop_type = loop_cfg['type']
    if inspect.isclass(loop_type):
        return loop_type
    if not isinstance(loop_type, str):
        return None
    if scope is None:
        return LOOPS.get(loop_type)
    with DefaultScope.overwrite_default_scope(scope):
        return LOOPS.get(loop_type)


def check_loop_keys(cfg: Config) -> None:
    """Refuse ``train_cfg`` / ``val_cfg`` / ``test_cfg`` keys their loop does not take.

    Args:
        cfg: The merged config. Loops whose class cannot be resolved, or that take
            ``**kwargs``, are not checked.

    Raises:
        ValueError: One line naming the config key, the loop, the keys it does not take and
            the keys it takes (with the short-run recipe for an epoch-based training loop).
    """
    scope = cfg.get('default_scope')
    for key, (_, passed) in _LOOP_KEYS.items():
        loop_cfg = cfg.get(key)
        if not isinstance(loop_cfg, dict):
            continue
        cls = _loop_class(key, loop_cfg, scope)
        if cls is None:
            continue
        params = inspect.signature(cls.__init__).parameters
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            continue
        accepted = [n for n in params if n not in ('self', *passed)]
        meta = ('type', 'by_epoch') if key == 'train_cfg' else ('type',)
        unknown = [k for k in loop_cfg if k not in accepted and k not in meta]
        if not unknown:
            continue
        hint = ''
        if cls is EpochBasedTrainLoop or (
            inspect.isclass(cls) and issubclass(cls, EpochBasedTrainLoop)
        ):
            hint = (
                '; for a short run of an epoch-based config use train_cfg.max_epochs=1 '
                'train_dataloader.dataset.indices=N (docs/training.md)'
            )
        raise ValueError(
            f'{key}: {cls.__name__} takes no {", ".join(unknown)}; its keys are '
            f'{", ".join(meta + tuple(accepted))}{hint}'
        )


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


@contextlib.contextmanager
def readable_checkpoint(filename: str, option: str) -> Iterator[None]:
    """One line for a checkpoint that cannot be read (truncated, not a checkpoint).

    Torch's error becomes a :class:`~t2r_plugin.errors.InvalidInputError` naming the file and
    the option; other errors (a strict load that does not fit) pass unchanged.
    """
    try:
        yield
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile) as err:
        text = str(err)
        if not isinstance(err, (EOFError, pickle.UnpicklingError, zipfile.BadZipFile)) and not any(
            s in text for s in ('zip archive', 'central directory', 'PytorchStreamReader')
        ):
            raise  # not the file: e.g. a strict load that does not fit
        from t2r_plugin.apis.checkpoint import checkpoint_problem

        raise InvalidInputError(f'{filename} ({option}): {checkpoint_problem(err)}') from None


@RUNNERS.register_module()
class Talk2RadarRunner(Runner):
    """mmengine's ``Runner`` that passes the top-level ``data_root`` to the loaders' datasets.

    It also refuses loop-config keys the configured loops do not take, before building
    anything (:func:`check_loop_keys`).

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
        given = copy.deepcopy(cfg)
        cfg = copy.deepcopy(cfg)
        check_loop_keys(cfg)
        keys = apply_data_root(cfg)
        cls._pending_given_cfg = given  # for dump_config, which __init__ may call
        try:
            runner = super().from_cfg(cfg)
        finally:
            cls._pending_given_cfg = None
        runner._data_root_keys = tuple(keys)
        return runner

    def __init__(self, *args, **kwargs) -> None:
        self._given_cfg = type(self)._pending_given_cfg
        super().__init__(*args, **kwargs)

    _pending_given_cfg = None

    def dump_config(self) -> None:
        """Save the config as given: datasets without their own ``data_root`` keep none.

        mmengine saves ``self.cfg`` beside the checkpoints; that copy had the top-level
        ``data_root`` written into each dataset (:func:`apply_data_root`), so
        ``mim test <saved config> --cfg-options data_root=NEW`` would still read the old data.
        """
        given = getattr(self, '_given_cfg', None)
        if given is None:
            return super().dump_config()
        applied, self.cfg = self.cfg, given
        try:
            return super().dump_config()
        finally:
            self.cfg = applied

    def load_checkpoint(self, filename: str, *args, **kwargs):
        """Mmengine's ``load_checkpoint`` (``load_from``); an unreadable file is one line."""
        with readable_checkpoint(filename, getattr(self, '_checkpoint_option', 'load_from')):
            return super().load_checkpoint(filename, *args, **kwargs)

    def resume(self, filename: str, *args, **kwargs) -> None:
        """Mmengine's ``resume`` (``--resume``); an unreadable file is one line."""
        self._checkpoint_option = 'resume'  # mmengine's resume reads through load_checkpoint
        try:
            with readable_checkpoint(filename, 'resume'):
                return super().resume(filename, *args, **kwargs)
        finally:
            self._checkpoint_option = 'load_from'

    def _log_env(self, env_cfg: dict) -> None:
        """The environment block of mmengine, with a line naming the plugin's copy in use.

        ``Plugin: t2r-plugin <version> from <path>``: an installed copy or a clone on
        ``PYTHONPATH``.
        """
        from mmengine.runner import runner as runner_module

        collect = runner_module.collect_env

        def collect_env():
            env = collect()
            env['Plugin'] = plugin_description()
            return env

        runner_module.collect_env = collect_env  # looked up by name in Runner._log_env
        try:
            super()._log_env(env_cfg)
        finally:
            runner_module.collect_env = collect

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
