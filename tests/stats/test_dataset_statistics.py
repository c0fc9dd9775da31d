"""``t2r stats`` counts what the generator wrote: prompts, referents, classes, tags, words and
the points inside every referent's box (checked against an independent convex-hull test)."""

import json
import os.path as osp
from collections import Counter

import numpy as np
import pytest
from scipy.spatial import Delaunay

from t2r_plugin.io.geometry import camera_box_corners
from t2r_plugin.io.kitti import calib_to_matrices, parse_label_line, read_calib
from t2r_plugin.stats import (
    dataset_statistics,
    format_tables,
    plot_statistics,
    points_in_camera_boxes,
    samples_from_infos,
    samples_from_root,
)


def manifest_prompts(root):
    """The generator's own record of every prompt: {(frame, k): (prompt, objects, tags)}."""
    prompts, per_frame = {}, Counter()
    with open(osp.join(root, 'prompts.jsonl'), encoding='utf-8') as f:
        for line in f:
            item = json.loads(line)
            k = per_frame[item['frame']]
            per_frame[item['frame']] += 1
            prompts[(item['frame'], k)] = item
    return prompts


def labelled_frames(dataset):
    """Frame ids of the labelled splits (train, val), from the split files."""
    return set(dataset.split_ids('train')) | set(dataset.split_ids('val'))


def hull_counts(dataset, sensor, prompts, labelled):
    """Points per referent class by an independent test: inside the convex hull of the box's
    8 corners, in the camera frame of ``sensor``'s own calibration. Returns (sums, counts)."""
    sums, counts = Counter(), Counter()
    width = 4 if sensor == 'lidar' else 7
    for (frame, _), p in prompts.items():
        if frame not in labelled:
            continue
        pts = np.fromfile(osp.join(dataset.frame_dir('velodyne', sensor=sensor), frame + '.bin'),
                          np.float32).reshape(-1, width)  # fmt: skip
        calib = read_calib(osp.join(dataset.frame_dir('calib', sensor=sensor), frame + '.txt'))
        lidar2cam = calib_to_matrices(calib)['lidar2cam']
        cam = pts[:, :3].astype(np.float64) @ lidar2cam[:3, :3].T + lidar2cam[:3, 3]
        for text in p['objects']:
            obj = parse_label_line(text, 'manifest')
            h, w, length = obj.dimensions
            corners = camera_box_corners([obj.location], [[length, h, w]], [obj.rotation_y])[0]
            sums[obj.name] += int((Delaunay(corners).find_simplex(cam) >= 0).sum())
            counts[obj.name] += 1
    return sums, counts


def test_counts_match_the_generator(synthetic_set):
    splits, data_root = samples_from_root(synthetic_set.root, synthetic_set.sensor)
    stats = dataset_statistics(splits, data_root, synthetic_set.sensor)

    prompts = manifest_prompts(synthetic_set.root)
    labelled = labelled_frames(synthetic_set)
    ours = [p for (frame, _), p in prompts.items() if frame in labelled]
    assert stats['prompts'] == len(prompts) == sum(len(v) for v in splits.values())
    assert stats['labelled_prompts'] == len(ours)
    assert stats['frames'] == synthetic_set.num_frames
    classes = Counter(parse_label_line(o, 'manifest').name for p in ours for o in p['objects'])
    assert stats['referents'] == sum(classes.values())
    assert {k: v['count'] for k, v in stats['referents_by_class'].items()} == dict(classes)
    per_prompt = Counter(len(p['objects']) for p in ours)
    assert stats['referents_per_prompt']['histogram'] == {
        str(k): per_prompt[k] for k in sorted(per_prompt)
    }
    lengths = [len(p['prompt'].split()) for p in prompts.values()]
    assert stats['prompt_words']['mean'] == pytest.approx(np.mean(lengths), abs=0.006)
    assert stats['prompt_words']['max'] == max(lengths)
    tags = Counter(t for p in prompts.values() for t in p['tags'])
    assert {k: v['count'] for k, v in stats['prompt_tags'].items()} == {
        t: tags[t] for t in ('motion', 'depth', 'velocity')
    }
    assert stats['paper']['referents'] == 20558

    sums, counts = hull_counts(synthetic_set, synthetic_set.sensor, prompts, labelled)
    means = stats['points_per_referent'][synthetic_set.sensor]['mean']
    assert set(means) == set(counts)
    for name, n in counts.items():
        assert means[name] == pytest.approx(sums[name] / n, abs=0.006)
    assert sum(sums.values()) > 50  # the boxes hold points: the check has content

    table = format_tables(stats)
    assert 'referents by class' in table and 'Radar5 (radar_5frames)' in table


def test_points_per_referent_of_every_sensor_folder(release_root):
    splits, data_root = samples_from_root(release_root.root, 'radar_5frames')
    stats = dataset_statistics(splits, data_root, 'radar_5frames')
    rows = stats['points_per_referent']
    # radar_5_scans holds the same scans as radar_5frames: one Radar5 row
    assert {k: v['row'] for k, v in rows.items()} == {
        'radar_5frames': 'Radar5',
        'radar': 'Radar1',
        'radar_3_scans': 'Radar3',
        'lidar': 'LiDAR',
    }
    prompts = manifest_prompts(release_root.root)
    labelled = labelled_frames(release_root)
    for sensor, row in rows.items():
        sums, counts = hull_counts(release_root, sensor, prompts, labelled)
        assert row['referents'] == sum(counts.values()) and row['prompts_without_frame'] == 0
        for name, n in counts.items():
            assert row['mean'][name] == pytest.approx(sums[name] / n, abs=0.006)
    # more scans, more points
    car = {row['row']: row['mean']['Car'] for row in rows.values()}
    assert car['Radar1'] < car['Radar3'] < car['Radar5']
    assert 'LiDAR (lidar)' in format_tables(stats)


def test_info_files_give_the_same_figures(synthetic_set):
    from_root = dataset_statistics(
        *samples_from_root(synthetic_set.root, synthetic_set.sensor), synthetic_set.sensor
    )
    splits, data_root, sensor = samples_from_infos(list(synthetic_set.infos.values()))
    from_infos = dataset_statistics(splits, data_root, sensor)
    for key in ('prompts', 'frames', 'referents', 'referents_by_class', 'points_per_referent'):
        assert from_infos[key] == from_root[key]


def test_points_in_camera_boxes_by_hand():
    # a 4 m long (x), 1.5 m high, 2 m wide box turned by 90 deg: long along the camera z axis
    box = np.array([[0.0, 1.0, 10.0, 4.0, 1.5, 2.0, np.pi / 2]])
    points = np.array(
        [
            [0.0, 0.5, 10.0],  # centre
            [0.0, 0.5, 11.9],  # 1.9 m ahead: inside (length runs along z now)
            [0.9, 0.5, 10.0],  # 0.9 m to the side: inside (half width 1 m)
            [1.5, 0.5, 10.0],  # 1.5 m to the side: outside
            [0.0, 1.1, 10.0],  # below the bottom (y down)
            [0.0, -0.6, 10.0],  # above the top
            [0.0, 1.0, 12.0],  # on a corner edge: boundaries are inside
        ]
    )
    assert points_in_camera_boxes(points, box)[:, 0].tolist() == [
        True,
        True,
        True,
        False,
        False,
        False,
        True,
    ]


def test_distributions_picture(synthetic_set, tmp_path):
    stats = dataset_statistics(
        *samples_from_root(synthetic_set.root, synthetic_set.sensor),
        synthetic_set.sensor,
        count_points=False,
    )
    assert 'points_per_referent' not in stats
    out = plot_statistics(stats, str(tmp_path / 'stats.png'))
    from PIL import Image

    with Image.open(out) as img:
        assert img.size == (1500, 850)
        pixels = np.asarray(img.convert('RGB'))
    # bars are drawn: a good share of the picture is the bar colour, not background
    bars = (np.abs(pixels.astype(int) - [0x3B, 0x6E, 0xA8]).sum(-1) < 30).mean()
    assert bars > 0.03


def test_vod_infos_give_the_statistics_that_apply(vod_set, capsys, tmp_path):
    """VoD detection infos (no prompts): frames, objects by class, points per object."""
    from t2r_plugin.cli import main
    from t2r_plugin.io.kitti import read_label_file

    paths = [vod_set.infos[s] for s in ('train', 'val')]
    out = str(tmp_path / 'vod_stats.json')
    assert main(['stats', '--infos', *paths, '--json', out]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith('VoD statistics of') and 'objects by class' in printed
    stats = json.loads(open(out).read())
    assert stats['source']['dataset'] == 'VoD' and 'prompts' not in stats
    # every label_2 object of the frames but DontCare, counted from the label files themselves
    expected = Counter()
    for split in ('train', 'val'):
        for frame in vod_set.split_ids(split):
            label = osp.join(vod_set.frame_dir('label_2'), frame + '.txt')
            expected.update(o.name for o in read_label_file(label) if o.name != 'DontCare')
    assert {k: v['count'] for k, v in stats['objects_by_class'].items()} == dict(expected)
    assert stats['objects'] == sum(expected.values())
    assert stats['frames'] == len(vod_set.split_ids('train')) + len(vod_set.split_ids('val'))
    radar = stats['points_per_object']['radar_5frames']
    assert radar['referents'] == stats['objects'] and radar['mean']
    # --png draws prompt distributions: refused in one line, before any work
    code = main(['stats', '--infos', *paths, '--png', str(tmp_path / 'x.png')])
    assert code == 2 and 'VoD detection infos have no prompts' in capsys.readouterr().err


def test_mixed_info_kinds_are_refused(vod_set, synthetic_set):
    from t2r_plugin.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match='among'):
        samples_from_infos([synthetic_set.infos['train'], vod_set.infos['train']])


def test_a_multi_sensor_conversion_counts_each_of_its_sensors(release_root, tmp_path, capsys):
    from t2r_plugin.cli import main
    from t2r_plugin.datasets.multi_sensor_converter import create_multi_sensor_info_files

    sensors = ['radar_5frames', 'lidar']
    written = create_multi_sensor_info_files(
        release_root.root, sensors, str(tmp_path / 'infos'), log=lambda m: None
    )
    out = tmp_path / 'stats.json'
    assert main(['stats', '--infos', written['train'], written['val'], '--json', str(out)]) == 0
    assert '(radar_5frames, lidar; boxes in the lidar frame)' in capsys.readouterr().out
    stats = json.loads(out.read_text())
    rows = stats['points_per_referent']
    assert list(rows) == sensors  # the conversion's sensors (the root holds five folders)
    prompts = manifest_prompts(release_root.root)
    labelled = labelled_frames(release_root)
    for sensor, row in rows.items():  # each sensor in its own camera frame, by the hull test
        sums, counts = hull_counts(release_root, sensor, prompts, labelled)
        assert row['referents'] == sum(counts.values()) and row['prompts_without_frame'] == 0
        for name, n in counts.items():
            assert row['mean'][name] == pytest.approx(sums[name] / n, abs=0.006)
    # the radar is counted through the conversion's own frame change: a wrong one shows
    splits, data_root, sensor = samples_from_infos([written['train'], written['val']])
    for data_list in splits.values():
        for sample in data_list:
            sample['sensors']['radar_5frames']['lidar2ref'][1][3] += 3.0  # 3 m off sideways
    wrong = dataset_statistics(splits, data_root, sensor)['points_per_referent']
    assert wrong['lidar'] == rows['lidar']
    assert wrong['radar_5frames']['mean']['Car'] < 0.5 * rows['radar_5frames']['mean']['Car']
