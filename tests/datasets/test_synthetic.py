"""The synthetic Talk2Radar generator: layout, determinism, calibration and radar physics."""

import json
import math
import os
import os.path as osp

import numpy as np
import pytest

from t2r_plugin.datasets.prompt_tags import infer_prompt_tags
from t2r_plugin.datasets.synthetic import generate_dataset, synthesize_frame
from t2r_plugin.datasets.synthetic.scene import CAMERA_INTRINSICS, CLASS_SPECS, SCAN_PERIOD
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import parse_label_line, read_calib, read_label_file
from t2r_plugin.io.vod_release import read_points, read_prompt, read_split

SENSOR = 'radar_5frames'


def _files(root):
    out = {}
    for dirpath, _, names in os.walk(root):
        for name in names:
            path = osp.join(dirpath, name)
            with open(path, 'rb') as f:
                out[osp.relpath(path, root)] = f.read()
    return out


def test_layout_and_manifest(synthetic_set):
    ids = [f'{i:05d}' for i in range(synthetic_set.num_frames)]
    splits = {s: read_split(synthetic_set.split_file(s)) for s in ('train', 'val', 'test')}
    assert all(splits.values())
    assert sorted(sum(splits.values(), [])) == ids  # disjoint and complete
    assert not osp.exists(osp.join(synthetic_set.root, 'ImageSets'))  # only in the sensor folder
    labelled = sorted(splits['train'] + splits['val'])
    for kind, ext in (
        ('velodyne', '.bin'),
        ('calib', '.txt'),
        ('label_2', '.txt'),
        ('prompt', '.txt'),
        ('image_2', '.jpg'),
    ):
        assert sorted(os.listdir(synthetic_set.frame_dir(kind))) == [i + ext for i in labelled]
        testing = synthetic_set.frame_dir(kind, 'testing')
        if kind == 'label_2':
            assert not osp.exists(testing)  # VoD's test labels are not public
        else:
            assert sorted(os.listdir(testing)) == [i + ext for i in splits['test']]
    with open(osp.join(synthetic_set.root, 'prompts.jsonl')) as f:
        entries = [json.loads(line) for line in f]
    assert len(entries) >= 2 * synthetic_set.num_frames  # several prompts per frame
    for e in entries:
        assert set(e) == {'frame', 'prompt', 'objects', 'tags'}
        assert e['tags'] == infer_prompt_tags(e['prompt'])
        assert bool(e['objects']) == (e['frame'] not in splits['test'])  # test: no labels
        for line in e['objects']:
            assert len(line.split()) == 16
            parse_label_line(line, 'manifest')
    # prompt/ and label_2/ hold each frame's first manifest prompt and its referents.
    first = {}
    for e in entries:
        first.setdefault(e['frame'], e)
    for fid, e in first.items():
        part = 'testing' if fid in splits['test'] else 'training'
        prompt_file = osp.join(synthetic_set.frame_dir('prompt', part), fid + '.txt')
        assert read_prompt(prompt_file) == e['prompt']
        if part == 'training':
            with open(osp.join(synthetic_set.frame_dir('label_2'), fid + '.txt')) as f:
                assert f.read().splitlines() == e['objects']


def test_deterministic_for_a_seed(tmp_path):
    a = generate_dataset(str(tmp_path / 'a'), 3, seed=9)
    generate_dataset(str(tmp_path / 'b'), 3, seed=9)
    generate_dataset(str(tmp_path / 'c'), 3, seed=10)
    json.dumps(a)  # JSON-serialisable summary
    fa, fb, fc = (_files(str(tmp_path / k)) for k in 'abc')
    assert fa == fb
    assert fa != fc
    assert a['frames'] == 3 and a['prompts'] == sum(1 for _ in open(a['manifest']))
    # A single frame is rebuilt identically on its own.
    frame = synthesize_frame(1, seed=9)
    bin_path = osp.join(str(tmp_path / 'a'), SENSOR, 'training', 'velodyne', '00001.bin')
    np.testing.assert_array_equal(read_points(bin_path, 7), frame.points)


@pytest.mark.parametrize(
    'sensor, scans', [('radar', 1), ('radar_3_scans', 3), ('radar_5_scans', 5)]
)
def test_scan_accumulation(tmp_path, sensor, scans):
    generate_dataset(str(tmp_path), 2, seed=1, sensor=sensor)
    pts = read_points(osp.join(str(tmp_path), sensor, 'training', 'velodyne', '00000.bin'), 7)
    assert pts.dtype == np.float32 and pts.shape[1] == 7
    assert set(np.unique(pts[:, 6]).tolist()) == set(float(-k) for k in range(scans))


def test_bad_arguments(tmp_path):
    with pytest.raises(InvalidInputError, match='sensors must be distinct names'):
        generate_dataset(str(tmp_path), 2, sensor='sonar')
    with pytest.raises(InvalidInputError, match='sensors must be distinct names'):
        generate_dataset(str(tmp_path), 2, sensors=['radar', 'radar'])
    with pytest.raises(InvalidInputError, match='num_frames'):
        generate_dataset(str(tmp_path), 0)


def test_labels_follow_kitti_geometry(synthetic_set):
    """Camera-frame label lines agree with an independent KITTI projection of their box."""
    fx, fy, cx, cy = CAMERA_INTRINSICS
    for fid in synthetic_set.split_ids('train')[:4]:
        calib = read_calib(osp.join(synthetic_set.frame_dir('calib'), fid + '.txt'))
        np.testing.assert_allclose(calib['P2'][:, :3], [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
        frame = synthesize_frame(int(fid), seed=synthetic_set.seed)
        for obj in frame.labels:
            h, w, length = obj.dimensions
            x, y, z = obj.location
            ry = obj.rotation_y
            # KITTI box corners: bottom centre, yaw about camera y.
            xs = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * length / 2
            ys = np.array([0, 0, 0, 0, -1, -1, -1, -1]) * h
            zs = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * w / 2
            c, s = math.cos(ry), math.sin(ry)
            corners = np.stack([c * xs + s * zs + x, ys + y, -s * xs + c * zs + z])
            uv = calib['P2'] @ np.vstack([corners, np.ones(8)])
            uv = uv[:2] / uv[2]
            box = [
                max(uv[0].min(), 0),
                max(uv[1].min(), 0),
                min(uv[0].max(), 1935),
                min(uv[1].max(), 1215),
            ]
            # Within a few pixels: the label box is the projection of the radar-frame box
            # (the sub-degree radar/camera tilt is not representable in a KITTI box).
            np.testing.assert_allclose(obj.bbox, box, atol=6.0)
            assert 0.0 <= obj.truncated <= 1.0 and obj.occluded in (0, 1, 2)
            alpha = (ry - math.atan2(x, z) + math.pi) % (2 * math.pi) - math.pi
            assert abs(obj.alpha - alpha) < 1e-3
            assert z > 0 and 0 <= box[0] < box[2] and 0 <= box[1] < box[3]


def test_radar_physics():
    """Doppler, scan displacement, field of view and class statistics."""
    counts = {c: [] for c in CLASS_SPECS}
    rcs = {c: [] for c in CLASS_SPECS}
    for index in range(80):
        frame = synthesize_frame(index, seed=2)
        pts = frame.points.astype(np.float64)
        ego = frame.ego_speed
        scan = -pts[:, 6]
        sensor_x = -ego * SCAN_PERIOD * scan
        rel = pts[:, :3].copy()
        rel[:, 0] -= sensor_x
        unit = rel / np.linalg.norm(rel, axis=1, keepdims=True)
        # v_r is the radial velocity relative to the moving ego: v_r_comp - ego * cos.
        np.testing.assert_allclose(pts[:, 4], pts[:, 5] - ego * unit[:, 0], atol=1e-3)
        clutter = frame.point_owner < 0
        azimuth = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
        assert np.all(np.abs(azimuth) <= 60.5) and np.all(pts[:, 0] > 0)
        for i, obj in enumerate(frame.objects):
            own = frame.point_owner == i
            counts[obj.category].append(int(own.sum()))
            rcs[obj.category].extend(pts[own, 3].tolist())
            assert abs(math.degrees(math.atan2(obj.center[1], obj.center[0]))) <= 28.5
            assert 3.0 <= obj.center[0] <= 48.0
            # v_r_compensated = radial component of the ground velocity (+ Doppler noise).
            vel = np.asarray(obj.velocity)
            radial = unit[own, 0] * vel[0] + unit[own, 1] * vel[1]
            spread = 0.05 + (CLASS_SPECS[obj.category]['doppler'] if np.hypot(*vel) > 0.1 else 0.0)
            assert np.all(np.abs(pts[own, 5] - radial) < 6 * spread + 1e-3)
            # Earlier scans sit where the object was: mean offset = -v * k * dt.
            for k in range(1, frame.num_scans):
                sel = own & (scan == k)
                if sel.sum() >= 3 and np.hypot(*vel) > 3:
                    cur = own & (scan == 0)
                    if cur.sum() >= 3:
                        shift = pts[sel, :2].mean(0) - pts[cur, :2].mean(0)
                        expect = -vel * k * SCAN_PERIOD
                        assert np.linalg.norm(shift - expect) < 0.6 * max(obj.size[:2])
        # Static clutter has no ground speed; ghosts (few) do.
        assert np.median(np.abs(pts[clutter, 5])) < 0.2
    means = {c: np.mean(v) for c, v in counts.items()}
    # Paper (Table II, Radar5): Car 18.7, Cyclist 12.1, Pedestrian 7.4 points per object.
    for cat, target in (('Car', 18.7), ('Cyclist', 12.1), ('Pedestrian', 7.4)):
        assert 0.75 * target < means[cat] < 1.25 * target, (cat, means[cat])
    assert np.mean(rcs['Car']) > np.mean(rcs['Cyclist']) > np.mean(rcs['Pedestrian'])


def test_label_file_lines_are_well_formed(synthetic_set):
    for fid in synthetic_set.split_ids('train')[:2]:
        for obj in read_label_file(osp.join(synthetic_set.frame_dir('label_2'), fid + '.txt')):
            assert obj.name in ('Car', 'Pedestrian', 'Cyclist')
            assert obj.score == 1.0


def test_sensors_option_writes_the_release_tree(tmp_path, capsys):
    from PIL import Image

    from t2r_plugin.cli import main

    root = tmp_path / 'data'
    args = ['synth', '--out', str(root), '--frames', '6', '--sensors', 'lidar,radar_3_scans']
    assert main(args + ['--root-imagesets']) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['sensors'] == ['lidar', 'radar_3_scans']
    assert sorted(p.name for p in root.iterdir()) == [
        'ImageSets',
        'lidar',
        'prompts.jsonl',
        'radar_3_scans',
    ]
    for split in ('train', 'val', 'test'):
        ids = (root / 'ImageSets' / f'{split}.txt').read_text()
        for sensor in ('lidar', 'radar_3_scans'):
            assert (root / sensor / 'ImageSets' / f'{split}.txt').read_text() == ids
    test_ids = (root / 'ImageSets' / 'test.txt').read_text().split()
    for sensor, width in (('lidar', 4), ('radar_3_scans', 7)):
        for fid in test_ids:
            pts = read_points(str(root / sensor / 'testing' / 'velodyne' / f'{fid}.bin'), width)
            if width == 4:
                assert len(pts) > 1000 and 0 <= pts[:, 3].min() and pts[:, 3].max() <= 1
            else:
                assert set(np.unique(pts[:, 6]).tolist()) <= {0.0, -1.0, -2.0}
            with Image.open(root / sensor / 'testing' / 'image_2' / f'{fid}.jpg') as image:
                assert (image.format, image.size) == ('JPEG', (1936, 1216))
        assert not (root / sensor / 'testing' / 'label_2').exists()
    with pytest.raises(SystemExit):
        main(['synth', '--out', str(tmp_path / 'x'), '--sensors', 'radar,sonar'])


def test_lidar_frame_is_the_radar_scene_seen_from_the_roof():
    from t2r_plugin.datasets.synthetic.scene import LIDAR_ORIGIN

    radar = synthesize_frame(3, seed=5, sensor='radar_5frames')
    lidar = synthesize_frame(3, seed=5, sensor='lidar')
    assert [p.text for p in lidar.prompts] == [p.text for p in radar.prompts]
    assert [str(a) for a in lidar.labels] == [str(b) for b in radar.labels]
    np.testing.assert_allclose(lidar.calib['P2'], radar.calib['P2'])
    tr_l, tr_r = lidar.calib['Tr_velo_to_cam'], radar.calib['Tr_velo_to_cam']
    np.testing.assert_allclose(tr_l[:, :3], tr_r[:, :3])
    np.testing.assert_allclose(tr_l[:, 3], tr_r[:, :3] @ np.array(LIDAR_ORIGIN) + tr_r[:, 3])
    assert lidar.points.shape[1] == 4 and lidar.sensor_origin == LIDAR_ORIGIN
    # every object is seen; the ground lies LIDAR_ORIGIN[2] + 0.75 m below the LiDAR
    assert set(np.unique(lidar.point_owner[lidar.point_owner >= 0])) == set(
        range(len(lidar.objects))
    )
    ground = lidar.points[lidar.point_owner < 0]
    assert np.median(ground[:, 2]) == pytest.approx(-0.75 - LIDAR_ORIGIN[2], abs=0.3)
