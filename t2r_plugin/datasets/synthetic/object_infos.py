"""Every object of a synthetic Talk2Radar set's frames, as a VoD info file inside the set.

A Talk2Radar ``label_2`` holds the referents of the frame's prompt only; the View-of-Delft
release holds every object of the frame, and ``Talk2RadarDataset(frame_distractors=PATH)``
takes the objects a prompt leaves out from its info file (``datasets/distractors.py``). The
generator writes the VoD layout of the same scenes without prompts (``generate_dataset(
prompts=False)``: the same seed and frame count give the same points, calibration and objects);
:func:`write_object_infos` writes it into a staging folder beside the set, converts its
training split into the set's sensor folder (``<sensor>/vod_infos_train.pkl``: the point paths,
relative to the root, name the set's own files, which hold the same points) and deletes the
staging folder. From the command line, the same file (and the val / test ones besides)::

    t2r synth --out TMP --frames N --seed S --no-prompts
    t2r create-data --root TMP --no-prompts --out DATA/radar_5frames
"""

from __future__ import annotations

import os.path as osp
import shutil
from typing import Callable, Optional

from t2r_plugin.errors import InvalidInputError

__all__ = ['OBJECT_INFOS', 'write_object_infos']

#: The file :func:`write_object_infos` writes, relative to the set's root (sensor
#: ``radar_5frames``): what the configs name as ``frame_distractors``.
OBJECT_INFOS = 'radar_5frames/vod_infos_train.pkl'


def _label_lines(path: str) -> set:
    with open(path, encoding='utf-8') as f:
        return {line.rstrip('\n') for line in f if line.strip()}


def write_object_infos(
    data_root: str,
    seed: int,
    sensor: str = 'radar_5frames',
    log: Optional[Callable[[str], None]] = None,
) -> str:
    """Write ``<data_root>/<sensor>/vod_infos_train.pkl``: every object of the set's frames.

    Args:
        data_root: A synthetic Talk2Radar set (``generate_dataset`` with prompts).
        seed: The seed it was generated with (the scenes are rebuilt from it).
        sensor: Its sensor folder.
        log: Where the converter's progress goes (None: nothing).

    Returns:
        The absolute path of the info file.

    Raises:
        InvalidInputError: No split files in the set, or ``seed`` does not rebuild its scenes
            (a training frame's ``label_2`` object is not among the rebuilt frame's objects;
            named with the file). Nothing is written then.
    """
    from t2r_plugin.datasets.vod_converter import create_info_files
    from t2r_plugin.io.outputs import staging_folder
    from t2r_plugin.io.vod_release import read_split

    from .writer import generate_dataset

    folder = osp.join(osp.abspath(data_root), sensor)
    splits = {}
    for split in ('train', 'val', 'test'):
        path = osp.join(folder, 'ImageSets', f'{split}.txt')
        if not osp.isfile(path):
            raise InvalidInputError(f'{path}: split file not found (not a synthetic set?)')
        splits[split] = read_split(path)
    frames = sum(len(ids) for ids in splits.values())
    with staging_folder(folder, 'objects') as tmp:
        generate_dataset(tmp, num_frames=frames, seed=seed, sensor=sensor, prompts=False)
        for fid in splits['train']:  # the rebuilt scenes must hold the set's referents
            own = osp.join(folder, 'training', 'label_2', f'{fid}.txt')
            rebuilt = osp.join(tmp, sensor, 'training', 'label_2', f'{fid}.txt')
            if osp.isfile(own) and not _label_lines(own) <= _label_lines(rebuilt):
                raise InvalidInputError(
                    f'{own}: an object not in the scene that seed {seed} rebuilds for frame '
                    f'{fid}: the set was written with another seed or frame count'
                )
        written = create_info_files(
            tmp,
            sensor,
            folder,
            splits=('train',),
            with_prompts=False,
            log=log or (lambda msg: None),
        )
    shutil.rmtree(tmp, ignore_errors=True)
    return osp.abspath(written['train'])
