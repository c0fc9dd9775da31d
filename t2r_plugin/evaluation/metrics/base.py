"""``InfoFileMetric``: the base of a metric that reads the evaluated dataset's info file.

Every metric of the plugin evaluates predictions against the ground truth of an info file
(docs/info_format.md): the file named by the evaluator's ``ann_file``, or, when that is unset,
the one the evaluated dataset names in its metainfo (mmengine's loops pass it on in
``dataset_meta``; every dataset of the plugin puts its ``ann_file`` there). This class resolves
that file, loads it without executing it (:func:`~t2r_plugin.io.safe_load.load_info_file`),
checks its shape and ``metainfo.dataset`` and indexes its samples by ``sample_idx``; a
subclass adds ``process`` / ``compute_metrics`` and, if it needs more checks of the file,
:meth:`InfoFileMetric._check_info_file`.
"""

from __future__ import annotations

import os.path as osp
from typing import Any, Dict, Optional

from mmengine.evaluator import BaseMetric

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.safe_load import check_sample_idx, load_info_file


def sample_field(obj: Any, key: str) -> Any:
    """Field of a data sample given as a dict (mmengine's evaluator) or a data element."""
    if isinstance(obj, dict):
        return obj[key]
    if hasattr(obj, key):
        return getattr(obj, key)
    return obj.metainfo[key]


class InfoFileMetric(BaseMetric):
    """A metric whose ground truth is the samples of an info file.

    Args:
        ann_file: The split's info file. None: the info file of the dataset evaluated
            (``dataset_meta['ann_file']``). When both are known they must be the same file.
        collect_device: See :class:`mmengine.evaluator.BaseMetric`.
        prefix: Key prefix (the subclass's ``default_prefix`` when None).
        backend_args: File backend arguments for loading ``ann_file``.
    """

    #: ``metainfo.dataset`` the info file must declare (None: any).
    DATASET: Optional[str] = None

    def __init__(
        self,
        ann_file: Optional[str] = None,
        collect_device: str = 'cpu',
        prefix: Optional[str] = None,
        backend_args: Optional[dict] = None,
    ) -> None:
        super().__init__(collect_device=collect_device, prefix=prefix)
        self._ann_file = ann_file
        self.backend_args = backend_args
        self._infos: Optional[Dict[int, dict]] = None
        self._metainfo: dict = {}

    @property
    def ann_file(self) -> str:
        """The info file evaluated: the one given, else the evaluated dataset's.

        Raises:
            InvalidInputError: Neither is known, or they differ.
        """
        evaluated = (self.dataset_meta or {}).get('ann_file')
        if self._ann_file is not None:
            if evaluated and osp.realpath(evaluated) != osp.realpath(self._ann_file):
                # e.g. a path derived from another data_root: the figures would be wrong
                raise InvalidInputError(
                    f'{type(self).__name__}: ann_file {self._ann_file} is not the info file '
                    f"of the dataset evaluated ({evaluated}); leave the evaluator's ann_file "
                    f"unset to evaluate the dataset's"
                )
            return self._ann_file
        if not evaluated:
            raise InvalidInputError(
                f"{type(self).__name__}: no ann_file: set the evaluator's ann_file, or "
                f'evaluate a dataset that names its info file in its metainfo (the datasets '
                f'of t2r-plugin do)'
            )
        return evaluated

    @property
    def infos(self) -> Dict[int, dict]:
        """``sample_idx -> info`` of :attr:`ann_file` (loaded and checked on first use)."""
        if self._infos is None:
            self._load_infos()
        return self._infos

    @property
    def metainfo(self) -> dict:
        """The ``metainfo`` of :attr:`ann_file`."""
        self.infos  # noqa: B018  (loads the file)
        return self._metainfo

    def _load_infos(self) -> None:
        if not osp.isfile(self.ann_file) and self.backend_args is None:
            raise InvalidInputError(f'{self.ann_file}: info file does not exist')
        data = load_info_file(self.ann_file, self.backend_args)  # allowlist: runs no code
        if not isinstance(data, dict) or not isinstance(data.get('data_list'), list):
            raise InvalidInputError(
                f'{self.ann_file}: not a {self.DATASET or "Talk2Radar"} info file (needs a dict '
                f'with metainfo and data_list, see docs/info_format.md)'
            )
        metainfo = data.get('metainfo') or {}
        dataset = metainfo.get('dataset')
        if self.DATASET is not None and dataset != self.DATASET:
            raise InvalidInputError(
                f'{self.ann_file}: metainfo.dataset is {dataset!r}, but '
                f'{type(self).__name__} evaluates {self.DATASET!r} info files'
            )
        self._check_info_file(data)
        infos = {}
        for k, info in enumerate(data['data_list']):
            if not isinstance(info, dict) or 'sample_idx' not in info:
                raise InvalidInputError(f'{self.ann_file}: data_list[{k}] has no sample_idx')
            idx = check_sample_idx(info['sample_idx'], f'{self.ann_file}: data_list[{k}]')
            if idx in infos:
                raise InvalidInputError(f'{self.ann_file}: sample_idx {idx} occurs twice')
            infos[idx] = info
        self._metainfo = dict(metainfo)
        self._infos = infos

    def _check_info_file(self, data: dict) -> None:
        """A subclass's checks of the loaded info file, before its samples are indexed.

        Args:
            data: The file's content (a dict with ``metainfo`` and a ``data_list`` list).

        Raises:
            InvalidInputError: The file cannot be evaluated by this metric.
        """

    def _info(self, sample_idx: int) -> dict:
        """The info of a predicted sample.

        Raises:
            InvalidInputError: The info file has no such sample.
        """
        try:
            return self.infos[int(sample_idx)]
        except KeyError:
            raise InvalidInputError(
                f'{self.ann_file}: predictions for sample_idx {sample_idx}, which the info '
                f'file does not contain (the evaluator and the data loader read different '
                f'info files?)'
            ) from None
