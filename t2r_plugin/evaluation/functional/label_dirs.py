"""Folders a metric writes label files into: never the ground truth, written all or nothing.

``Talk2RadarMetric(pred_label_dir=...)`` writes one KITTI file per sample, named by its frame
or prompt id. Pointed at the dataset's ``label_2`` folder it would overwrite the ground truth
with predictions, so every output folder is compared with every ground-truth folder (and with
the other output folders) before anything is written: the same folder, one inside the other,
or one containing the other is refused, naming both. The files of one folder are written into
a temporary folder beside it first and moved in when all are complete, so a failure leaves
the folder as it was. Light: the standard library only.
"""

from __future__ import annotations

import os
import os.path as osp
import shutil
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.file_names import id_file_path
from t2r_plugin.io.outputs import (
    check_output_file,
    commit_files,
    naming_path,
    staging_folder,
)

#: The folder names of KITTI ground truth inside a sensor folder's ``training``/``testing``.
GROUND_TRUTH_FOLDER = 'label_2'


def _real(path: str) -> str:
    return osp.normcase(osp.realpath(osp.abspath(path)))


def folder_relation(a: str, b: str) -> Optional[str]:
    """How folder ``a`` relates to folder ``b``: ``'is'``, ``'is inside'``, ``'contains'``, None."""
    ra, rb = _real(a), _real(b)
    if ra == rb:
        return 'is'
    if ra.startswith(rb.rstrip(os.sep) + os.sep):
        return 'is inside'
    if rb.startswith(ra.rstrip(os.sep) + os.sep):
        return 'contains'
    return None


def ground_truth_dirs(data: dict) -> List[str]:
    """The ``label_2`` folders an info file's samples come from.

    Args:
        data: The info file's content (``metainfo.data_root`` and the samples'
            ``lidar_points.lidar_path``, ``<sensor>/<training|testing>/velodyne/<id>.bin``).

    Returns:
        Absolute folders (existing or not), without repeats.
    """
    meta = data.get('metainfo') if isinstance(data.get('metainfo'), dict) else {}
    root = meta.get('data_root') if isinstance(meta.get('data_root'), str) else None
    folders = []
    sensor = meta.get('sensor')
    if root and isinstance(sensor, str):
        for part in ('training', 'testing'):
            folders.append(osp.join(root, sensor, part, GROUND_TRUTH_FOLDER))
    for info in data.get('data_list') or []:
        points = info.get('lidar_points') if isinstance(info, dict) else None
        path = points.get('lidar_path') if isinstance(points, dict) else None
        if not isinstance(path, str) or not path:
            continue
        if not osp.isabs(path) and root:
            path = osp.join(root, path)
        folders.append(osp.join(osp.dirname(osp.dirname(path)), GROUND_TRUTH_FOLDER))
    seen, out = set(), []
    for folder in folders:
        key = _real(folder)
        if key not in seen:
            seen.add(key)
            out.append(osp.abspath(folder))
    return out


def check_label_output_dirs(
    outputs: Sequence[Tuple[str, str]], ground_truth: Iterable[str], source: str
) -> None:
    """Refuse output folders that are, hold or sit inside a ground-truth or another output folder.

    Args:
        outputs: ``(argument name, folder)`` of every folder that will be written.
        ground_truth: Ground-truth label folders (:func:`ground_truth_dirs`).
        source: Who writes (e.g. the metric and its info file), for the message.

    Raises:
        InvalidInputError: Naming the argument, both folders and how they overlap; or an
            output path that exists and is not a folder.
    """
    ground_truth = list(ground_truth)
    for i, (what, folder) in enumerate(outputs):
        if osp.exists(folder) and not osp.isdir(folder):
            raise InvalidInputError(f'{source}: {what} {folder} exists and is not a folder')
        for gt in ground_truth:
            relation = folder_relation(folder, gt)
            if relation:
                raise InvalidInputError(
                    f'{source}: {what} {folder} {relation} the ground-truth folder {gt}; '
                    f'writing label files there would overwrite or mix with the ground truth. '
                    f'Choose a folder outside the dataset'
                )
        for other_what, other in outputs[i + 1 :]:
            relation = folder_relation(folder, other)
            if relation:
                raise InvalidInputError(
                    f'{source}: {what} {folder} {relation} {other_what} {other}; give each '
                    f'its own folder'
                )


def prepare_output_dir(folder: str, what: str, source: str) -> None:
    """Create ``folder`` if needed and check that files can be written there (before the work).

    Raises:
        InvalidInputError: The folder cannot be created or written, naming it.
    """
    try:
        os.makedirs(folder, exist_ok=True)
        check_output_file(osp.join(folder, '.t2r-write-check'), f'{what} file')
    except OSError as err:
        raise InvalidInputError(
            f'{source}: {what} {folder} cannot be created ({err.strerror or err})'
        ) from None


def write_label_folder(folder: str, files: Dict[str, str]) -> None:
    """Write ``name -> text`` as ``folder/<name>.txt``, all or nothing.

    Every file is written into a temporary folder beside ``folder`` first; only when all are
    complete are they moved in together (:func:`t2r_plugin.io.outputs.commit_files`: a
    failing rename rolls back the others). Other files in ``folder`` stay.
    """
    os.makedirs(folder, exist_ok=True)
    with staging_folder(folder, 'labels') as tmp:  # deleted on an error or interruption
        with naming_path(folder):  # a full disk names the folder
            for name, text in files.items():
                path = id_file_path(tmp, name, '.txt', 'label file name')
                with open(path, 'w', encoding='utf-8') as f:
                    f.write(text)
        # all renamed in, or none (a failing rename rolls back the others)
        commit_files(
            [(osp.join(tmp, f'{name}.txt'), osp.join(folder, f'{name}.txt')) for name in files]
        )
        shutil.rmtree(tmp, ignore_errors=True)  # emptied by the renames
