"""Writes synthetic frames exactly as the Talk2Radar / VoD release lays them out.

Every sensor folder is a KITTI root of its own (``<out>/<sensor>/ImageSets``, ``training/``,
``testing/``; see :mod:`t2r_plugin.io.vod_release`); test frames go to ``testing/`` without
``label_2``. Points go through :mod:`t2r_plugin.io.vod_release`, labels and calibration
through :mod:`t2r_plugin.io.kitti`; the same seed gives byte-identical files.
"""

from __future__ import annotations

import functools
import io
import json
import os
import os.path as osp
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import format_label_line, write_calib
from t2r_plugin.io.outputs import describe_os_error
from t2r_plugin.io.vod_release import (
    SENSOR_NUM_FEATURES,
    SPLIT_PARTS,
    VOD_IMAGE_SHAPE,
    write_points,
)
from t2r_plugin.progress import track

from .grammar import CATEGORIES
from .scene import PROMPT_SAMPLINGS, synthesize_frame

SPLIT_FRACTIONS = (('train', 0.60), ('val', 0.15), ('test', 0.25))
#: The sensor folders the generator can write (the release's five names).
SENSOR_FOLDERS = tuple(SENSOR_NUM_FEATURES)
#: The prompt of a scene without a describable object (it refers to nothing).
FALLBACK_PROMPT = 'Find the truck on the left.'


def split_frames(frame_ids: List[str], seed: int) -> Dict[str, List[str]]:
    """Deterministic train / val / test split of frame ids.

    60 / 15 / 25 %; every split is non-empty when there are at least 3 frames.
    """
    n = len(frame_ids)
    order = np.random.default_rng([seed, 7919]).permutation(n)
    n_val = int(round(n * SPLIT_FRACTIONS[1][1]))
    n_test = int(round(n * SPLIT_FRACTIONS[2][1]))
    if n >= 3:
        n_val, n_test = max(1, n_val), max(1, n_test)
    elif n == 2:
        n_val, n_test = 1, 0
    else:
        n_val = n_test = 0
    val = sorted(frame_ids[i] for i in order[:n_val])
    test = sorted(frame_ids[i] for i in order[n_val : n_val + n_test])
    train = sorted(frame_ids[i] for i in order[n_val + n_test :])
    return dict(train=train, val=val, test=test)


@functools.lru_cache(maxsize=1)
def camera_image_jpeg() -> bytes:
    """A plain 1936 x 1216 JPEG (sky over road), the ``image_2`` file of every frame.

    Encoded once per process (about 15 kB): only the image size matters to the converter, and
    writing the same bytes keeps the generator fast.
    """
    from PIL import Image, ImageDraw

    height, width = VOD_IMAGE_SHAPE
    image = Image.new('RGB', (width, height), (112, 112, 108))
    ImageDraw.Draw(image).rectangle([0, 0, width - 1, int(0.46 * height)], fill=(172, 190, 210))
    buf = io.BytesIO()
    image.save(buf, 'JPEG', quality=50, optimize=True)
    return buf.getvalue()


def _makedirs(path: str) -> None:
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise InvalidInputError(f'cannot create a folder: {describe_os_error(err)}') from None


def _write_text(path: str, text: str) -> None:
    with open(path, 'w', encoding='utf-8') as f:
        f.write(text)


def generate_dataset(
    out_dir: str,
    num_frames: int,
    seed: int = 0,
    sensor: str = 'radar_5frames',
    prompts_per_frame: int = 3,
    sensors: Optional[Sequence[str]] = None,
    root_imagesets: bool = False,
    prompts: bool = True,
    prompt_sampling: str = 'random',
) -> dict:
    """Write a synthetic Talk2Radar dataset in the release layout (package docstring).

    Args:
        out_dir: Dataset root to create (existing files of the same ids are overwritten).
        num_frames: Number of frames (>= 1).
        seed: Seed; the same seed gives byte-identical files.
        sensor: The sensor folder to write when ``sensors`` is None.
        prompts_per_frame: Prompts per frame in the manifest (>= 1).
        sensors: Several sensor folders of the same scenes (any of ``radar``,
            ``radar_3_scans``, ``radar_5frames``, ``radar_5_scans``, ``lidar``); the first one
            gives the summary's point statistics.
        root_imagesets: Also write the split files to ``<out>/ImageSets/`` (the converter
            accepts both places; the release has them in each sensor folder).
        prompts: False: the View-of-Delft layout without prompts (no ``prompt/`` folder, no
            ``prompts.jsonl``), ``label_2`` holding every object of the frame; the same seed
            gives the same scenes (points, calibration, objects) as with prompts.
        prompt_sampling: ``'random'`` or ``'contrastive'`` (prompts whose constraints all
            matter, with their counterfactuals; see :func:`synthesize_frame`).

    Returns:
        JSON-serialisable summary: paths, counts per split / class / tag, mean returns per
        object and class, mean prompt length, wall time.
    """
    if num_frames < 1:
        raise InvalidInputError(f'num_frames must be >= 1, got {num_frames}')
    if prompts_per_frame < 1:
        raise InvalidInputError(f'prompts_per_frame must be >= 1, got {prompts_per_frame}')
    if prompt_sampling not in PROMPT_SAMPLINGS:
        raise InvalidInputError(
            f'prompt_sampling must be one of {PROMPT_SAMPLINGS}, got {prompt_sampling!r}'
        )
    sensors = list(sensors) if sensors is not None else [sensor]
    unknown = [s for s in sensors if s not in SENSOR_FOLDERS]
    if unknown or not sensors or len(set(sensors)) != len(sensors):
        raise InvalidInputError(
            f'sensors must be distinct names out of {list(SENSOR_FOLDERS)}, got {sensors}'
        )
    if osp.exists(out_dir) and not osp.isdir(out_dir):
        raise InvalidInputError(f'{out_dir}: output folder is an existing file')
    try:
        return _generate(
            out_dir,
            num_frames,
            seed,
            prompts_per_frame,
            sensors,
            root_imagesets,
            prompts,
            prompt_sampling,
        )
    except OSError as err:
        raise InvalidInputError(describe_os_error(err, out_dir)) from None


def _generate(
    out_dir: str,
    num_frames: int,
    seed: int,
    prompts_per_frame: int,
    sensors: List[str],
    root_imagesets: bool,
    prompts: bool = True,
    prompt_sampling: str = 'random',
) -> dict:
    start = time.perf_counter()
    frame_ids = [f'{i:05d}' for i in range(num_frames)]
    splits = split_frames(frame_ids, seed)
    part_of = {fid: SPLIT_PARTS[name] for name, ids in splits.items() for fid in ids}
    image = camera_image_jpeg()

    dirs = {}
    for name in sensors:
        for part in ('training', 'testing'):
            kinds = ('velodyne', 'calib', 'image_2') + ('prompt',) * prompts
            kinds += ('label_2',) if part == 'training' else ()
            dirs[name, part] = {k: osp.join(out_dir, name, part, k) for k in kinds}
            for d in dirs[name, part].values():
                _makedirs(d)
        _makedirs(osp.join(out_dir, name, 'ImageSets'))

    objects_per_class = {c: 0 for c in CATEGORIES}
    referents_per_class = {c: 0 for c in CATEGORIES}
    points_per_class = {c: 0 for c in CATEGORIES}
    points_per_sensor = {name: 0 for name in sensors}
    tag_counts = {'motion': 0, 'depth': 0, 'velocity': 0}
    num_prompts = num_words = 0
    manifest_path = osp.join(out_dir, 'prompts.jsonl') if prompts else os.devnull
    with open(manifest_path, 'w', encoding='utf-8') as manifest:
        for index, fid in enumerate(track(frame_ids, desc='synth')):  # stderr, terminals only
            part = part_of[fid]
            for k, name in enumerate(sensors):
                frame = synthesize_frame(index, seed, name, prompts_per_frame, prompt_sampling)
                folders = dirs[name, part]
                write_points(osp.join(folders['velodyne'], fid + '.bin'), frame.points)
                write_calib(osp.join(folders['calib'], fid + '.txt'), **frame.calib)
                with open(osp.join(folders['image_2'], fid + '.jpg'), 'wb') as f:
                    f.write(image)
                lines = [format_label_line(rec) for rec in frame.labels]
                first = frame.prompts[0] if frame.prompts else None
                if part == 'training':
                    referents = first.referents if first is not None else []
                    if not prompts:  # VoD: every object of the frame
                        referents = range(len(lines))
                    _write_text(
                        osp.join(folders['label_2'], fid + '.txt'),
                        ''.join(lines[i] + '\n' for i in referents),
                    )
                # A scene without a describable object still gets a (referent-free) prompt.
                if prompts:
                    _write_text(
                        osp.join(folders['prompt'], fid + '.txt'),
                        (first.text if first else FALLBACK_PROMPT) + '\n',
                    )
                points_per_sensor[name] += len(frame.points)
                if k == 0:
                    stats_frame, stats_lines = frame, lines
            frame, lines = stats_frame, stats_lines
            for prompt in frame.prompts if prompts else ():
                # Test frames are released without labels: their prompts carry no objects.
                objects = [lines[i] for i in prompt.referents] if part == 'training' else []
                manifest.write(
                    json.dumps(
                        dict(frame=fid, prompt=prompt.text, objects=objects, tags=prompt.tags)
                    )
                    + '\n'
                )
                num_prompts += 1
                num_words += len(prompt.text.split())
                for tag in prompt.tags:
                    tag_counts[tag] += 1
                for i in prompt.referents:
                    referents_per_class[frame.objects[i].category] += 1
            counts = np.bincount(
                frame.point_owner[frame.point_owner >= 0], minlength=len(frame.objects)
            )
            for obj, count in zip(frame.objects, counts):
                objects_per_class[obj.category] += 1
                points_per_class[obj.category] += int(count)

    imagesets = [osp.join(out_dir, name, 'ImageSets') for name in sensors]
    if root_imagesets:
        imagesets.append(osp.join(out_dir, 'ImageSets'))
        _makedirs(imagesets[-1])
    for folder in imagesets:
        for name, ids in splits.items():
            _write_text(osp.join(folder, f'{name}.txt'), ''.join(i + '\n' for i in ids))
    return dict(
        out_dir=osp.abspath(out_dir),
        sensor=sensors[0],
        sensors=sensors,
        seed=seed,
        frames=num_frames,
        prompts=num_prompts,
        prompt_sampling=prompt_sampling,
        manifest=osp.join(osp.abspath(out_dir), 'prompts.jsonl') if prompts else None,
        splits={k: len(v) for k, v in splits.items()},
        objects_per_class=objects_per_class,
        referents_per_class=referents_per_class,
        mean_points_per_object={
            c: round(points_per_class[c] / objects_per_class[c], 2) if objects_per_class[c] else 0.0
            for c in CATEGORIES
        },
        mean_points_per_frame=round(points_per_sensor[sensors[0]] / num_frames, 1),
        mean_points_per_frame_by_sensor={
            name: round(n / num_frames, 1) for name, n in points_per_sensor.items()
        },
        prompts_with_tag=tag_counts,
        mean_prompt_words=round(num_words / max(num_prompts, 1), 2),
        seconds=round(time.perf_counter() - start, 3),
    )
