"""Info files holding several sensor folders of the same frames (4D radar and LiDAR).

``t2r create-data --root ROOT --sensors radar_5frames,lidar --out DIR`` converts each sensor
folder as ``--sensor`` does (:func:`~.converter.create_info_files`, every check included),
then joins them sample by sample. Each sample is the reference sensor's (its
``lidar_points``, calibration and boxes: the boxes are in the reference frame; LiDAR by
default) plus a ``sensors`` entry naming every sensor's cloud and its ``lidar2ref``, the 4 x 4
map from that sensor's frame to the reference frame,
``inv(lidar2cam_reference) @ lidar2cam_sensor`` (each ``R0_rect @ Tr_velo_to_cam`` of its own
folder's calibration), which :class:`~.multi_sensor_transforms.LoadMultiSensorPoints` applies.

The folders must agree: the same samples (frame and prompt), the same labels and prompts.
A frame converted from one folder only, or whose labels or prompt differ, is an error naming
both folders' files; nothing is written then.
"""

from __future__ import annotations

import os
import os.path as osp
import tempfile
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from t2r_plugin.datasets.vod_converter import (
    create_info_files,
    info_file_name,
    write_pickles_atomically,
)
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.safe_load import load_info_file

#: Sample fields that must be the same in every sensor folder's conversion.
_SAME_FIELDS = ('instances', 'prompt', 'prompt_tags')


def _sample_key(info: dict) -> tuple:
    return info.get('frame_id'), info.get('prompt_id')


def _frame_file(root: str, sensor: str, info_or_id, kind: str, split: str) -> str:
    frame_id = info_or_id if isinstance(info_or_id, str) else info_or_id['frame_id']
    part = 'testing' if split == 'test' else 'training'
    ext = '.bin' if kind == 'velodyne' else '.txt'
    return osp.join(root, sensor, part, kind, frame_id + ext)


def _lidar2cam(info: dict) -> np.ndarray:
    return np.asarray(info['images']['CAM2']['lidar2cam'], dtype=np.float64)


def default_reference(sensors: Sequence[str]) -> str:
    """The reference sensor when none is named: ``lidar`` if among ``sensors``, else the first."""
    return 'lidar' if 'lidar' in sensors else sensors[0]


def sensor_to_reference(sensor_lidar2cam, reference_lidar2cam) -> np.ndarray:
    """The 4 x 4 map ``lidar2ref`` from a sensor's frame to the reference sensor's frame.

    Both sensors see the same camera: ``inv(lidar2cam_reference) @ lidar2cam_sensor``, each
    ``R0_rect @ Tr_velo_to_cam`` of its own folder's calibration
    (:func:`~t2r_plugin.io.kitti.calib_to_matrices`).

    Args:
        sensor_lidar2cam: (4, 4) the sensor's frame -> rectified camera.
        reference_lidar2cam: (4, 4) the reference sensor's frame -> rectified camera.

    Returns:
        (4, 4) float64, applied to points by
        :func:`~t2r_plugin.datasets.transforms.multi_sensor.to_reference_frame`.
    """
    reference = np.asarray(reference_lidar2cam, dtype=np.float64)
    return np.linalg.inv(reference) @ np.asarray(sensor_lidar2cam, dtype=np.float64)


def join_sensor_infos(root: str, infos: Dict[str, dict], reference: str, split: str) -> dict:
    """One split's infos of several sensors joined into multi-sensor samples.

    Args:
        root: The dataset root (for the messages).
        infos: ``{sensor: the split's info file content}``, from one conversion each.
        reference: The sensor whose frame the samples (boxes, calibration) are in.
        split: The split (for the messages).

    Returns:
        The reference's info content, each sample with ``sensors``, and ``metainfo`` with
        ``sensors`` and ``reference_sensor``.

    Raises:
        InvalidInputError: A sample of one folder only, or labels / prompts that differ,
            naming both folders' files.
    """
    ref = infos[reference]
    others = {s: {_sample_key(i): i for i in d['data_list']} for s, d in infos.items()}
    for sensor, by_key in others.items():
        if sensor == reference:
            continue
        ref_keys = {_sample_key(i) for i in ref['data_list']}
        for key in sorted(set(by_key) ^ ref_keys, key=str):
            has, lacks = (sensor, reference) if key in by_key else (reference, sensor)
            raise InvalidInputError(
                f'{split} frame {key[0]} (prompt {key[1]}) converted from '
                f'{_frame_file(root, has, key[0], "velodyne", split)} but not from '
                f'{_frame_file(root, lacks, key[0], "velodyne", split)}: the sensor folders '
                f'must hold the same frames and prompts'
            )
    data_list = []
    for info in ref['data_list']:
        key = _sample_key(info)
        ref_cam = _lidar2cam(info)
        sensors = {}
        for sensor in infos:
            other = others[sensor][key]
            for field in _SAME_FIELDS:
                if other.get(field) != info.get(field):
                    kind = 'label_2' if field == 'instances' else 'prompt'
                    raise InvalidInputError(
                        f'{split} frame {key[0]}: {field} differ between '
                        f'{_frame_file(root, reference, info, kind, split)} and '
                        f'{_frame_file(root, sensor, other, kind, split)}'
                    )
            lidar2ref = sensor_to_reference(_lidar2cam(other), ref_cam)
            sensors[sensor] = dict(other['lidar_points'], lidar2ref=lidar2ref.tolist())
        data_list.append(dict(info, sensors=sensors))
    metainfo = dict(ref['metainfo'], sensors=list(infos), reference_sensor=reference)
    return dict(ref, metainfo=metainfo, data_list=data_list)


#: The per-frame files every sensor folder must hold for the same frames: (folder, extension).
#: ``prompt/`` is not among them (prompts may come from a manifest); the join compares them.
_FRAME_FILES = (('velodyne', '.bin'), ('calib', '.txt'), ('label_2', '.txt'))


def check_same_frames(root: str, sensors: Sequence[str]) -> None:
    """Raise unless the sensor folders hold point, calibration and label files of the same frames.

    Args:
        root: The dataset root.
        sensors: The sensor folders.

    Raises:
        InvalidInputError: A frame's point, calibration or label file in one folder but not
            in another, naming the file found and the one missing.
    """
    first = sensors[0]
    for part in ('training', 'testing'):
        for kind, ext in _FRAME_FILES:
            stems = {}
            for sensor in sensors:
                folder = osp.join(root, sensor, part, kind)
                names = os.listdir(folder) if osp.isdir(folder) else []
                stems[sensor] = {n[: -len(ext)] for n in names if n.endswith(ext)}
            for sensor in sensors[1:]:
                for fid in sorted(stems[first] ^ stems[sensor]):
                    has, lacks = (first, sensor) if fid in stems[first] else (sensor, first)
                    raise InvalidInputError(
                        f'{osp.join(root, has, part, kind, fid + ext)} has no counterpart '
                        f'{osp.join(root, lacks, part, kind, fid + ext)}: the sensor folders '
                        f'must hold the same frames'
                    )


def create_multi_sensor_info_files(
    root: str,
    sensors: Sequence[str],
    out_dir: str,
    reference: Optional[str] = None,
    manifest: Optional[str] = None,
    with_prompts: bool = True,
    info_format: str = 'pkl',
    log: Optional[Callable[[str], None]] = None,
    **options,
) -> Dict[str, str]:
    """Write multi-sensor ``talk2radar_infos_<split>`` files (module docstring).

    Args:
        root: The dataset root holding every sensor folder.
        sensors: Two or more distinct sensor folders, e.g. ``['radar_5frames', 'lidar']``.
        out_dir: Output folder.
        reference: The sensor whose frame the boxes are in; default ``lidar`` when converted,
            else the first.
        manifest: As in :func:`~.converter.create_info_files` (the same for every sensor).
        with_prompts: As in :func:`~.converter.create_info_files`.
        info_format: ``pkl`` or ``json``.
        log: As in :func:`~.converter.create_info_files`.
        **options: Other :func:`~.converter.create_info_files` arguments.

    Returns:
        ``{split: written info file}``.

    Raises:
        InvalidInputError: Bad arguments, a folder that does not convert, or folders that
            disagree (see `join_sensor_infos`); nothing is written then.
    """
    sensors = [str(s) for s in sensors]
    if len(sensors) < 2 or len(set(sensors)) != len(sensors):
        raise InvalidInputError(
            f'--sensors needs two or more distinct sensor folders, got {",".join(sensors)}'
        )
    reference = reference or default_reference(sensors)
    if reference not in sensors:
        raise InvalidInputError(
            f'the reference sensor {reference!r} is not one of --sensors {",".join(sensors)}'
        )
    check_same_frames(root, sensors)
    per_sensor: Dict[str, Dict[str, dict]] = {}
    with tempfile.TemporaryDirectory(prefix='t2r-sensors-') as tmp:
        for sensor in sensors:
            written = create_info_files(
                root,
                sensor,
                osp.join(tmp, sensor),
                manifest=manifest,
                with_prompts=with_prompts,
                log=log,
                **options,
            )
            per_sensor[sensor] = {split: load_info_file(p) for split, p in written.items()}
    splits: List[str] = list(per_sensor[reference])
    for sensor, by_split in per_sensor.items():
        if set(by_split) != set(splits):
            raise InvalidInputError(
                f'{osp.join(root, sensor)} converts the splits {sorted(by_split)} but '
                f'{osp.join(root, reference)} {sorted(splits)}'
            )
    outputs = {}
    for split in splits:
        joined = join_sensor_infos(
            root, {s: per_sensor[s][split] for s in sensors}, reference, split
        )
        outputs[osp.join(out_dir, info_file_name(split, with_prompts, info_format))] = joined
    os.makedirs(out_dir, exist_ok=True)
    write_pickles_atomically(outputs)
    result = {}
    for path, data in outputs.items():
        result[data['metainfo']['split']] = path
        if log is not None:
            log(
                f'create-data: {data["metainfo"]["split"]}: {len(data["data_list"])} samples of '
                f'{", ".join(sensors)} (boxes in the {reference} frame) -> {path}'
            )
    return result
