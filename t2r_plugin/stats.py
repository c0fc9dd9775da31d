"""Dataset statistics of a Talk2Radar conversion, as the paper's dataset section reports them.

``t2r stats --root ROOT --sensor SENSOR`` (or ``--infos FILE``) counts, over the prompts of the
converted splits: prompts, frames, referents (the objects a prompt refers to; ``DontCare``
rows are not objects), referents per prompt, referents by class, the mean number of points
inside a referent's box by class and sensor (every point-sensor folder of the root: Radar1,
Radar3, Radar5, LiDAR; on a multi-sensor conversion, ``create-data --sensors``, its sensors,
each read as the conversion gives it), prompt length in words, prompt tags (motion / depth /
velocity) and the most frequent words. :data:`PAPER` holds the paper's figures (Talk2Radar
section "Dataset Statistics", the referent/point table and the dataset comparison) for the
comparison that docs/data.md explains.

A point is inside a referent when it lies in the KITTI camera box (bottom centre, l h w,
rotation_y) after the frame's own ``lidar2cam`` of that sensor (boundaries included); nothing
is re-expressed in another box convention, so the count is the same for every sensor frame.
A sensor of a multi-sensor sample reaches the camera through the conversion's own frame
change, ``lidar2cam_reference @ lidar2ref``, so the count also checks that transform.

On VoD detection infos (``t2r create-data --no-prompts``, ``metainfo.dataset == 'VoD'``: one
sample per frame, no prompts) the statistics that apply are given instead
(:func:`vod_statistics`): frames, objects (every ``label_2`` object but ``DontCare``), objects
per frame, objects by class and the mean points per object by class and sensor.

Light: numpy and the standard library (Matplotlib only for the PNG); no torch, no mmdet3d.
"""

from __future__ import annotations

import contextlib
import os.path as osp
import re
import sys
import tempfile
from collections import Counter
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.outputs import atomic_write
from t2r_plugin.progress import track

#: Point-sensor folders and their row names in the paper's table.
SENSOR_ROWS: Dict[str, str] = {
    'radar': 'Radar1',
    'radar_3_scans': 'Radar3',
    'radar_5frames': 'Radar5',
    'radar_5_scans': 'Radar5',
    'lidar': 'LiDAR',
}
#: Float32 columns of each sensor's point files.
_SENSOR_FEATURES = {
    'radar': 7,
    'radar_3_scans': 7,
    'radar_5frames': 7,
    'radar_5_scans': 7,
    'lidar': 4,
}
#: Classes in the order of the paper's table (VoD class strings).
PAPER_CLASSES: Tuple[str, ...] = (
    'Pedestrian',
    'Cyclist',
    'Car',
    'motor',
    'truck',
    'bicycle',
    'rider',
    'moped_scooter',
    'bicycle_rack',
    'human_depiction',
    'ride_other',
    'vehicle_other',
)
TAGS: Tuple[str, ...] = ('motion', 'depth', 'velocity')
#: Words left out of the frequent-word list (they say nothing about the referents).
STOP_WORDS = frozenset(
    'a an the of to in on at is are and or with that which who whose it its this these those be '
    'for from by as i me my we us our you your please can could if am there here than some any '
    'find locate looking look show see m s'.split()
)

#: The paper's figures (Talk2Radar: Table "Statistics of referent object number and point
#: clouds", Table "Comparison of 3D visual grounding datasets", "Dataset Statistics" and
#: "Subset Settings"). Class counts are as printed; the printed shares of ``rider`` (7.8 %) and
#: ``human_depiction`` (2.3 %) do not match their counts (0.8 % and 0.2 % of 20,455).
PAPER: Dict[str, object] = dict(
    referents=20558,
    mean_prompt_words=14.30,
    referents_per_prompt_range=[1, 11],
    splits=dict(train=5139, val=1296, test=2247),
    referents_by_class=dict(
        Pedestrian=3487,
        Cyclist=3234,
        Car=9336,
        motor=73,
        truck=27,
        bicycle=2442,
        rider=159,
        moped_scooter=470,
        bicycle_rack=1165,
        human_depiction=48,
        ride_other=11,
        vehicle_other=3,
    ),
    points_per_referent=dict(
        Radar1=dict(Pedestrian=2.0, Cyclist=3.8, Car=3.6, motor=3.4, truck=17.7, bicycle=1.4,
                    rider=1.7, moped_scooter=1.8, bicycle_rack=3.0, ride_other=2.5),
        Radar3=dict(Pedestrian=5.3, Cyclist=9.6, Car=11.8, motor=19.1, truck=65.2, bicycle=4.3,
                    rider=3.6, moped_scooter=7.1, bicycle_rack=9.8, ride_other=8.0),
        Radar5=dict(Pedestrian=7.4, Cyclist=12.1, Car=18.7, motor=44.4, truck=128.0,
                    bicycle=7.0, rider=4.2, moped_scooter=9.6, bicycle_rack=14.3, ride_other=9.5),
        LiDAR=dict(Pedestrian=258.9, Cyclist=211.5, Car=771.6, motor=1378.3, truck=7338.4,
                   bicycle=174.2, rider=273.9, moped_scooter=232.9, bicycle_rack=215.5,
                   ride_other=6.0),
    ),
)  # fmt: skip


# --------------------------------------------------------------------------------------------
# geometry (numpy)


def points_in_camera_boxes(points_cam: np.ndarray, boxes_cam: np.ndarray) -> np.ndarray:
    """Which points lie in which KITTI camera boxes (boundaries included).

    Args:
        points_cam: (N, 3) points in the rectified camera frame (x right, y down, z forward; m).
        boxes_cam: (M, 7) camera boxes ``x, y, z, l, h, w, rotation_y`` (bottom centre, as the
            info files store ``bbox_3d``; m, rad).

    Returns:
        (N, M) bool mask.
    """
    pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    boxes = np.asarray(boxes_cam, dtype=np.float64).reshape(-1, 7)
    d = pts[:, None, :] - boxes[None, :, :3]  # (N, M, 3)
    cos, sin = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    # inverse of the box rotation about the camera y axis (t2r_plugin.io.kitti corners)
    local_x = cos * d[..., 0] - sin * d[..., 2]
    local_z = sin * d[..., 0] + cos * d[..., 2]
    length, height, width = boxes[:, 3], boxes[:, 4], boxes[:, 5]
    eps = 1e-9
    return (
        (np.abs(local_x) <= length / 2 + eps)
        & (np.abs(local_z) <= width / 2 + eps)
        & (d[..., 1] <= eps)
        & (d[..., 1] >= -height - eps)
    )


def _to_camera(xyz: np.ndarray, lidar2cam: np.ndarray) -> np.ndarray:
    mat = np.asarray(lidar2cam, dtype=np.float64)
    return np.asarray(xyz, dtype=np.float64) @ mat[:3, :3].T + mat[:3, 3]


# --------------------------------------------------------------------------------------------
# samples


def load_samples(path: str) -> Tuple[dict, List[dict]]:
    """``(metainfo, data_list)`` of a Talk2Radar or VoD info file, checked as its dataset does.

    Read without executing anything in it, through
    :func:`~t2r_plugin.io.safe_load.check_info_samples` with the keys of the dataset the file
    declares (``metainfo.dataset``: ``VoD`` for VoD detection infos, else Talk2Radar's).
    """
    from t2r_plugin.io.safe_load import (
        TALK2RADAR_ID_KEYS,
        TALK2RADAR_REQUIRED_KEYS,
        VOD_ID_KEYS,
        VOD_REQUIRED_KEYS,
        check_info_samples,
        load_info_file,
    )

    raw = load_info_file(path)
    meta = raw.get('metainfo') if isinstance(raw, dict) else None
    vod = isinstance(meta, dict) and meta.get('dataset') == 'VoD'
    required, ids = (VOD_REQUIRED_KEYS, VOD_ID_KEYS) if vod else (
        TALK2RADAR_REQUIRED_KEYS, TALK2RADAR_ID_KEYS)  # fmt: skip
    meta, data_list = check_info_samples(raw, path, required, ids)
    return meta, list(data_list)


def samples_from_root(
    root: str, sensor: str, manifest: Optional[str] = None
) -> Tuple[Dict[str, List[dict]], str]:
    """Convert a release folder in memory (``t2r create-data`` into a temporary folder).

    Returns:
        ``({split: data_list}, data_root)``. The converter's messages go to stderr.
    """
    from t2r_plugin.datasets.vod_converter import create_info_files

    with tempfile.TemporaryDirectory(prefix='t2r-stats-') as tmp:
        with contextlib.redirect_stdout(sys.stderr):
            written = create_info_files(root, sensor=sensor, out_dir=tmp, manifest=manifest)
        splits, data_root = {}, osp.abspath(root)
        for split, path in written.items():
            meta, data_list = load_samples(path)
            splits[split] = data_list
            data_root = meta.get('data_root', data_root)
    if not splits:
        raise InvalidInputError(f'{root}: no split was converted for sensor {sensor!r}')
    return splits, data_root


#: ``metainfo.dataset`` values ``t2r stats`` reads: Talk2Radar infos and VoD detection infos.
STATS_DATASETS = ('Talk2Radar', 'VoD')


def samples_from_infos(paths: Sequence[str]) -> Tuple[Dict[str, List[dict]], str, str]:
    """``({name: data_list}, data_root, sensor)`` of info files (one entry per file).

    The files must all be Talk2Radar infos or all VoD detection infos (``metainfo.dataset``);
    :func:`dataset_statistics` tells them apart by their samples (VoD ones have no prompt).
    """
    splits, data_root, sensor, dataset = {}, None, None, None
    for path in paths:
        if not osp.isfile(path):
            raise InvalidInputError(f'{path}: info file not found')
        meta, data_list = load_samples(path)
        if meta.get('dataset') not in STATS_DATASETS:
            raise InvalidInputError(
                f'{path}: metainfo.dataset is {meta.get("dataset")!r}; t2r stats reads '
                'Talk2Radar infos and VoD detection infos (t2r create-data [--no-prompts])'
            )
        if dataset is not None and meta['dataset'] != dataset:
            raise InvalidInputError(
                f'{path}: a {meta["dataset"]} info file among {dataset} ones; give one kind'
            )
        dataset = meta['dataset']
        name = osp.splitext(osp.basename(path))[0]
        name = name.replace('talk2radar_infos_', '').replace('vod_infos_', '')
        splits[name] = data_list
        data_root = data_root or meta.get('data_root')
        sensor = sensor or meta.get('sensor')
    if not data_root:
        raise InvalidInputError(f'{paths[0]}: metainfo has no data_root')
    return splits, data_root, sensor or 'radar_5frames'


def is_labelled(sample: dict) -> bool:
    """Whether a sample comes from a labelled part of the release (``training/``).

    The test frames under ``testing/`` carry prompts but no labels: no referents to count.
    """
    parts = sample['lidar_points']['lidar_path'].replace('\\', '/').split('/')
    return not (len(parts) >= 3 and parts[-3] == 'testing')


def _referents(sample: dict) -> List[dict]:
    return [inst for inst in sample.get('instances', []) if inst.get('name') != 'DontCare']


def _point_file(data_root: str, lidar_path: str, sensor: str, main: str) -> Tuple[str, str]:
    """Point and calibration files of the frame of ``lidar_path`` in ``sensor``'s folder.

    The info paths are ``<sensor folder>/<part>/velodyne/<id>.bin``; another sensor's files sit
    at the same place in its own folder, with its own calibration.
    """
    parts = lidar_path.replace('\\', '/').split('/')
    if len(parts) < 4 or parts[-2] != 'velodyne':
        raise InvalidInputError(f'{lidar_path}: not a <sensor>/<part>/velodyne/<id>.bin point path')
    folder = parts[:-3]
    if sensor != main:
        folder = folder[:-1] + [sensor]
    frame = osp.splitext(parts[-1])[0]
    base = osp.join(data_root, *folder, parts[-3])
    return osp.join(base, 'velodyne', parts[-1]), osp.join(base, 'calib', frame + '.txt')


def point_sensors(data_root: str, main: str) -> List[str]:
    """The sensor folders of ``data_root`` to count points in: ``main`` and the others present."""
    found = [main]
    for name in SENSOR_ROWS:
        if name != main and osp.isdir(osp.join(data_root, name)):
            if SENSOR_ROWS[name] == SENSOR_ROWS[main]:
                continue  # radar_5frames / radar_5_scans: the same scans under two names
            found.append(name)
    return found


def conversion_sensors(samples: Sequence[dict]) -> Optional[List[str]]:
    """The sensor folders of a multi-sensor conversion (``create-data --sensors``), in order.

    None when the samples are of one sensor (no ``sensors`` entry).
    """
    for sample in samples:
        entries = sample.get('sensors')
        if isinstance(entries, dict) and entries:
            return [str(k) for k in entries]
    return None


def _sensor_entry(sample: dict, sensor: str) -> Optional[Tuple[str, np.ndarray]]:
    """``(point path, lidar2ref)`` of ``sensor`` in a multi-sensor sample (None: not there).

    Raises:
        InvalidInputError: A ``lidar2ref`` that is not a finite rigid 4 x 4 matrix.
    """
    entries = sample.get('sensors')
    entry = entries.get(sensor) if isinstance(entries, dict) else None
    if not isinstance(entry, dict) or 'lidar_path' not in entry:
        return None
    matrix = np.asarray(entry.get('lidar2ref', np.nan), dtype=np.float64)
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise InvalidInputError(
            f'frame {sample.get("frame_id")}: sensors.{sensor}.lidar2ref is not a finite 4 x 4 '
            'matrix'
        )
    return str(entry['lidar_path']), matrix


def _frame_points(
    data_root: str, sample: dict, sensor: str, main: str, cache: dict
) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """(points in the camera frame, lidar2cam) of a sample's frame in ``sensor`` (None: absent).

    A sensor of a multi-sensor sample is read as the conversion gives it: its point file,
    moved into the sample's reference frame with its ``lidar2ref``, then into the camera
    with the sample's ``lidar2cam``. Any other sensor is read from its own folder with its
    own calibration.
    """
    from t2r_plugin.io.kitti import calib_to_matrices, read_calib
    from t2r_plugin.io.vod_release import read_points

    ref_cam = np.asarray(sample['images']['CAM2']['lidar2cam'], dtype=np.float64)
    entry = _sensor_entry(sample, sensor)
    if entry is not None:
        points_file = osp.join(data_root, entry[0])
        if points_file in cache:
            return cache[points_file]
        points = read_points(points_file, _SENSOR_FEATURES[sensor], allow_empty=True)
        lidar2cam = ref_cam @ entry[1]
        cache.clear()
        cache[points_file] = (_to_camera(points[:, :3], lidar2cam), lidar2cam)
        return cache[points_file]
    points_file, calib_file = _point_file(
        data_root, sample['lidar_points']['lidar_path'], sensor, main
    )
    if points_file in cache:
        return cache[points_file]
    if sensor != main and not osp.isfile(points_file):
        return None
    points = read_points(points_file, _SENSOR_FEATURES[sensor], allow_empty=True)
    if sensor == main:
        lidar2cam = ref_cam
    else:
        lidar2cam = calib_to_matrices(read_calib(calib_file))['lidar2cam']
    cache.clear()  # samples of one frame are adjacent: keep one frame per sensor
    cache[points_file] = (_to_camera(points[:, :3], lidar2cam), lidar2cam)
    return cache[points_file]


# --------------------------------------------------------------------------------------------
# statistics


def _histogram(values: Iterable[int]) -> Dict[str, int]:
    counts = Counter(int(v) for v in values)
    return {str(k): counts[k] for k in sorted(counts)}


def _summary(values: Sequence[float]) -> dict:
    if not len(values):
        return dict(mean=None, median=None, min=None, max=None)
    arr = np.asarray(values)
    return dict(
        mean=round(float(arr.mean()), 2),
        median=float(np.median(arr)),
        min=arr.min().item(),
        max=arr.max().item(),
    )


def words(prompt: str) -> List[str]:
    """The words of a prompt; numbers count as words.

    Runs of letters and digits, joined by ``. / ' -`` inside a word (``7.5``, ``m/s``,
    ``car's``, ``left-hand``).
    """
    return re.findall(r"[A-Za-z0-9]+(?:[./'-][A-Za-z0-9]+)*", prompt)


def dataset_statistics(
    splits: Dict[str, List[dict]],
    data_root: str,
    sensor: str,
    sensors: Optional[Sequence[str]] = None,
    count_points: bool = True,
    top_words: int = 20,
) -> dict:
    """The statistics of the samples of every split (see the module docstring).

    Args:
        splits: ``{split: data_list}`` (info entries, ``docs/info_format.md``).
        data_root: Root the info paths are relative to.
        sensor: The sensor of the infos' point paths.
        sensors: Sensor folders to count points in (default: :func:`point_sensors`).
        count_points: Count the points in the referents' boxes (reads every point file).
        top_words: Length of the frequent-word list.

    Returns:
        A JSON-serialisable dict: ``splits``, ``prompts``, ``labelled_prompts`` (those of the
        labelled ``training/`` part, which the referent figures count), ``frames``, ``referents``,
        ``referents_per_prompt``, ``referents_by_class``, ``points_per_referent``
        (``{sensor: {class: mean}}``), ``prompt_words``, ``prompt_tags``, ``top_words`` and
        ``paper``.
    """
    samples = [s for data_list in splits.values() for s in data_list]
    if samples and all('prompt' not in s for s in samples):  # VoD detection infos
        return vod_statistics(splits, data_root, sensor, sensors, count_points)
    if not samples:
        raise InvalidInputError(f'{data_root}: the infos hold no prompt')
    converted = conversion_sensors(samples)
    if sensors is None:
        sensors = converted or point_sensors(data_root, sensor)
    sensors = list(sensors)
    labelled = [s for s in samples if is_labelled(s)]
    per_prompt = [len(_referents(s)) for s in labelled]
    classes = Counter(inst['name'] for s in labelled for inst in _referents(s))
    lengths = [len(words(s['prompt'])) for s in samples]
    tags = Counter(t for s in samples for t in (s.get('prompt_tags') or []))
    vocabulary = Counter(
        w.lower()
        for s in samples
        for w in words(s['prompt'])
        if w.lower() not in STOP_WORDS and not w[0].isdigit()
    )
    total = sum(classes.values())
    source = dict(data_root=data_root, sensor=sensor)
    if converted:  # the boxes are in the reference (``sensor``) frame
        source['sensors'] = converted
    stats = dict(
        source=source,
        splits={
            name: dict(prompts=len(dl), frames=len({s['frame_id'] for s in dl}))
            for name, dl in splits.items()
        },
        prompts=len(samples),
        labelled_prompts=len(labelled),
        frames=len({s['frame_id'] for s in samples}),
        referents=total,
        referents_per_prompt=dict(_summary(per_prompt), histogram=_histogram(per_prompt)),
        referents_by_class={
            name: dict(count=n, share=round(n / total, 4) if total else 0.0)
            for name, n in sorted(classes.items(), key=lambda kv: (-kv[1], kv[0]))
        },
        prompt_words=dict(_summary(lengths), histogram=_histogram(lengths)),
        prompt_tags={t: dict(count=tags[t], share=round(tags[t] / len(samples), 4)) for t in TAGS},
        top_words=[[w, n] for w, n in vocabulary.most_common(top_words)],
        paper=PAPER,
    )
    if count_points:
        stats['points_per_referent'] = _points_per_referent(labelled, data_root, sensor, sensors)
    return stats


def vod_statistics(
    splits: Dict[str, List[dict]],
    data_root: str,
    sensor: str,
    sensors: Optional[Sequence[str]] = None,
    count_points: bool = True,
) -> dict:
    """The statistics that apply to VoD detection infos (one prompt-less sample per frame).

    Args:
        splits: ``{split: data_list}`` of ``t2r create-data --no-prompts`` infos.
        data_root: Root the info paths are relative to.
        sensor: The sensor of the infos' point paths.
        sensors: Sensor folders to count points in (default: :func:`point_sensors`).
        count_points: Count the points in the objects' boxes (reads every point file).

    Returns:
        A JSON-serialisable dict: ``source`` (with ``dataset='VoD'``), ``splits`` (frames
        each), ``frames``, ``labelled_frames`` (of ``training/``, which the object figures
        count), ``objects`` (every labelled object but ``DontCare``, the classes the
        benchmark ignores included), ``objects_per_frame``, ``objects_by_class`` and
        ``points_per_object`` (``{sensor: {class: mean}}``).
    """
    samples = [s for data_list in splits.values() for s in data_list]
    if sensors is None:
        sensors = conversion_sensors(samples) or point_sensors(data_root, sensor)
    sensors = list(sensors)
    labelled = [s for s in samples if is_labelled(s)]
    per_frame = [len(_referents(s)) for s in labelled]
    classes = Counter(inst['name'] for s in labelled for inst in _referents(s))
    total = sum(classes.values())
    stats = dict(
        source=dict(data_root=data_root, sensor=sensor, dataset='VoD'),
        splits={name: dict(frames=len(dl)) for name, dl in splits.items()},
        frames=len({s['frame_id'] for s in samples}),
        labelled_frames=len(labelled),
        objects=total,
        objects_per_frame=dict(_summary(per_frame), histogram=_histogram(per_frame)),
        objects_by_class={
            name: dict(count=n, share=round(n / total, 4) if total else 0.0)
            for name, n in sorted(classes.items(), key=lambda kv: (-kv[1], kv[0]))
        },
    )
    if count_points:
        stats['points_per_object'] = _points_per_referent(labelled, data_root, sensor, sensors)
    return stats


def format_vod_tables(stats: dict) -> str:
    """The statistics of :func:`vod_statistics` as terminal tables."""
    src, opf = stats['source'], stats['objects_per_frame']
    lines = [
        f'VoD statistics of {src["data_root"]} ({src["sensor"]}): detection infos without '
        "prompts, so no prompt, referent or word figures (those are Talk2Radar's)",
        '  splits: ' + ', '.join(f'{k} {v["frames"]} frames' for k, v in stats['splits'].items()),
        f'  frames {stats["frames"]} (labelled {stats["labelled_frames"]}), objects '
        f'{stats["objects"]} (DontCare regions left out), per labelled frame '
        f'{_fmt(opf["mean"])} (min {_fmt(opf["min"])}, max {_fmt(opf["max"])})',
        '',
        f'  {"objects by class":<20}{"count":>10}{"share":>8}',
    ]
    names = [c for c in PAPER_CLASSES if c in stats['objects_by_class']]
    names += [c for c in stats['objects_by_class'] if c not in names]
    for name in names:
        row = stats['objects_by_class'][name]
        lines.append(f'  {name:<20}{row["count"]:>10}{100 * row["share"]:>7.1f}%')
    points = stats.get('points_per_object')
    if points:
        lines += ['', '  mean points per object']
        lines.append(f'  {"sensor":<24}' + ''.join(f'{n[:14]:>16}' for n in names))
        for sensor, row in points.items():
            cells = ''.join(f'{_fmt(row["mean"].get(n)):>16}' for n in names)
            lines.append(f'  {row["row"] + " (" + sensor + ")":<24}' + cells)
    return '\n'.join(lines)


def _points_per_referent(
    samples: List[dict], data_root: str, main: str, sensors: Sequence[str]
) -> Dict[str, Dict[str, object]]:
    sums = {s: Counter() for s in sensors}
    counts = {s: Counter() for s in sensors}
    missing = Counter()
    ordered = sorted(samples, key=lambda s: s['lidar_points']['lidar_path'])
    caches = {s: {} for s in sensors}
    for sample in track(ordered, desc='stats: points in referents'):
        refs = _referents(sample)
        if not refs:
            continue
        boxes = np.array([inst['bbox_3d'] for inst in refs], dtype=np.float64).reshape(-1, 7)
        for sensor in sensors:
            frame = _frame_points(data_root, sample, sensor, main, caches[sensor])
            if frame is None:
                missing[sensor] += 1
                continue
            inside = points_in_camera_boxes(frame[0], boxes).sum(axis=0)
            for inst, n in zip(refs, inside):
                sums[sensor][inst['name']] += int(n)
                counts[sensor][inst['name']] += 1
    out: Dict[str, Dict[str, object]] = {}
    for sensor in sensors:
        means = {
            name: round(sums[sensor][name] / counts[sensor][name], 2)
            for name in sorted(counts[sensor], key=lambda n: -counts[sensor][n])
        }
        out[sensor] = dict(
            row=SENSOR_ROWS.get(sensor, sensor),
            mean=means,
            referents=sum(counts[sensor].values()),
            prompts_without_frame=missing[sensor],
        )
    return out


# --------------------------------------------------------------------------------------------
# output


def _classes_in_order(stats: dict) -> List[str]:
    seen = list(stats['referents_by_class'])
    return [c for c in PAPER_CLASSES if c in seen] + [c for c in seen if c not in PAPER_CLASSES]


def format_tables(stats: dict) -> str:
    """The statistics as terminal tables, with the paper's figures beside them."""
    if stats['source'].get('dataset') == 'VoD':
        return format_vod_tables(stats)
    paper = stats['paper']
    src = stats['source']
    what = src['sensor']
    if src.get('sensors'):
        what = f'{", ".join(src["sensors"])}; boxes in the {src["sensor"]} frame'
    lines = [f'Talk2Radar statistics of {src["data_root"]} ({what})']
    split_text = ', '.join(
        f'{k} {v["prompts"]} prompts / {v["frames"]} frames' for k, v in stats['splits'].items()
    )
    lines += [
        f'  splits: {split_text}',
        # The paper's samples are VoD frame ids with one prompt each: prompts = frames there.
        '  paper splits (prompts = frames): '
        + ', '.join(f'{k} {v}' for k, v in paper['splits'].items()),
        '',
        f'  {"":<28}{"this set":>12}{"paper":>12}',
        f'  {"prompts":<28}{stats["prompts"]:>12}{sum(paper["splits"].values()):>12}',
        f'  {"  with labels":<28}{stats["labelled_prompts"]:>12}{"":>12}',
        f'  {"frames":<28}{stats["frames"]:>12}{sum(paper["splits"].values()):>12}',
        f'  {"referents":<28}{stats["referents"]:>12}{paper["referents"]:>12}',
    ]
    rpp, pw = stats['referents_per_prompt'], stats['prompt_words']
    lo, hi = paper['referents_per_prompt_range']
    lines += [
        f'  {"referents per prompt":<28}{_fmt(rpp["mean"]):>12}'
        f'{paper["referents"] / sum(paper["splits"].values()):>12.2f}',
        f'  {"  min - max":<28}{_fmt(rpp["min"]) + " - " + _fmt(rpp["max"]):>12}'
        f'{f"{lo} - {hi}":>12}',
        f'  {"prompt length (words)":<28}{_fmt(pw["mean"]):>12}{paper["mean_prompt_words"]:>12.2f}',
        f'  {"  min - max":<28}{_fmt(pw["min"]) + " - " + _fmt(pw["max"]):>12}{"":>12}',
        '',
        '  prompt tags:  '
        + '   '.join(
            f'{t} {v["count"]} ({100 * v["share"]:.1f} %)' for t, v in stats['prompt_tags'].items()
        ),
        '',
        f'  {"referents by class":<20}{"this set":>10}{"share":>8}{"paper":>8}{"share":>8}',
    ]
    paper_total = sum(paper['referents_by_class'].values())
    for name in _classes_in_order(stats):
        ours = stats['referents_by_class'][name]
        theirs = paper['referents_by_class'].get(name)
        lines.append(
            f'  {name:<20}{ours["count"]:>10}{100 * ours["share"]:>7.1f}%'
            + (f'{theirs:>8}{100 * theirs / paper_total:>7.1f}%' if theirs is not None else '')
        )
    points = stats.get('points_per_referent')
    if points:
        names = _classes_in_order(stats)
        lines += ['', '  mean points per referent (this set / paper)']
        lines.append(f'  {"sensor":<24}' + ''.join(f'{n[:14]:>16}' for n in names))
        for sensor, row in points.items():
            theirs = paper['points_per_referent'].get(row['row'], {})
            cells = ''.join(
                f'{_fmt(row["mean"].get(n)) + " / " + _fmt(theirs.get(n)):>16}' for n in names
            )
            lines.append(f'  {row["row"] + " (" + sensor + ")":<24}' + cells)
    if stats['top_words']:
        lines += ['', '  frequent words: ' + ', '.join(f'{w} {n}' for w, n in stats['top_words'])]
    return '\n'.join(lines)


def _fmt(value) -> str:
    """Counts as integers, means with 2 decimals (1 from 10 on), None as ``-``."""
    if value is None:
        return '-'
    if isinstance(value, int):
        return str(value)
    return f'{value:.1f}' if abs(value) >= 10 else f'{value:.2f}'


def plot_statistics(stats: dict, out_file: str) -> str:
    """A PNG of the distributions (the paper's statistics figure plus the tables' bars).

    Panels: (a) frequent words, (b) referents per prompt, (c) prompt length in words,
    (d) referents by class, (e) mean points per referent by class and sensor (log scale),
    (f) prompt tags. Written atomically (:func:`t2r_plugin.io.outputs.atomic_write`); returns
    ``out_file``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 8.5), dpi=100, layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    colour = '#3b6ea8'

    ax = axes[0, 0]
    top = stats['top_words'][:15][::-1]
    ax.barh([w for w, _ in top], [n for _, n in top], color=colour)
    ax.set_title('(a) frequent words (stop words left out)', fontsize=10)
    ax.set_xlabel('occurrences')

    ax = axes[0, 1]
    hist = stats['referents_per_prompt']['histogram']
    ax.bar([int(k) for k in hist], list(hist.values()), color=colour)
    ax.set_title(
        f'(b) referents per prompt (mean {_fmt(stats["referents_per_prompt"]["mean"])})',
        fontsize=10,
    )
    ax.set_xlabel('referents')
    ax.set_ylabel('prompts')

    ax = axes[0, 2]
    hist = stats['prompt_words']['histogram']
    ax.bar([int(k) for k in hist], list(hist.values()), color=colour, width=0.9)
    mean = stats['prompt_words']['mean']
    ax.axvline(mean, color='black', lw=1, ls='--', label=f'mean {mean:.2f}')
    ax.axvline(
        PAPER['mean_prompt_words'],
        color='#d7191c',
        lw=1,
        ls=':',
        label=f'paper {PAPER["mean_prompt_words"]:.2f}',
    )
    ax.legend(fontsize=8)
    ax.set_title('(c) prompt length', fontsize=10)
    ax.set_xlabel('words')
    ax.set_ylabel('prompts')

    names = _classes_in_order(stats)
    ax = axes[1, 0]
    ours = [100 * stats['referents_by_class'][n]['share'] for n in names]
    paper_total = sum(PAPER['referents_by_class'].values())
    theirs = [100 * PAPER['referents_by_class'].get(n, 0) / paper_total for n in names]
    x = np.arange(len(names))
    ax.bar(x - 0.2, ours, 0.4, color=colour, label='this set')
    ax.bar(x + 0.2, theirs, 0.4, color='#bbbbbb', label='paper')
    ax.set_xticks(x, names, rotation=40, ha='right', fontsize=8)
    ax.set_ylabel('share of referents (%)')
    ax.set_title(f'(d) referents by class ({stats["referents"]} referents)', fontsize=10)
    ax.legend(fontsize=8)

    ax = axes[1, 1]
    points = stats.get('points_per_referent') or {}
    width = 0.8 / max(1, len(points))
    shown = []
    for k, (sensor, row) in enumerate(points.items()):
        xs = x - 0.4 + (k + 0.5) * width
        values = [row['mean'].get(n, 0) or 0 for n in names]
        ax.bar(xs, values, width, label=f'{row["row"]} ({sensor})')
        theirs = PAPER['points_per_referent'].get(row['row'], {})
        marks = [(xv, theirs[n]) for xv, n in zip(xs, names) if n in theirs]
        if marks:
            ax.scatter(
                *zip(*marks),
                marker='_',
                s=260,
                color='black',
                zorder=3,
                label='paper' if not any('paper' in t for t in shown) else None,
            )
            shown.append('paper')
        shown += [v for v in values if v] + [v for _, v in marks]
    numbers = [v for v in shown if not isinstance(v, str) and v > 0]
    if numbers and max(numbers) / min(numbers) > 30:
        ax.set_yscale('log')
    if points:
        ax.legend(fontsize=8)
    ax.set_xticks(x, names, rotation=40, ha='right', fontsize=8)
    ax.set_ylabel('mean points per referent')
    ax.set_title('(e) points per referent by class and sensor', fontsize=10)

    ax = axes[1, 2]
    shares = [100 * stats['prompt_tags'][t]['share'] for t in TAGS]
    ax.bar(TAGS, shares, color=colour)
    ax.set_ylabel('prompts with the tag (%)')
    ax.set_title('(f) prompt tags', fontsize=10)

    fig.suptitle(
        f'Talk2Radar statistics: {stats["prompts"]} prompts, {stats["frames"]} frames '
        f'({stats["source"]["sensor"]})',
        fontsize=12,
    )
    atomic_write(out_file, lambda f: fig.savefig(f, format='png'))
    return out_file
