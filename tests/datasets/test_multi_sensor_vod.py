"""``t2r create-data --sensors radar_5frames,lidar --no-prompts``: plain VoD detection with both
sensors in one set of ``vod_infos_*`` files.

On the VoD layout of the synthetic scenes (``vod_set``: ``label_2`` with every object, no
prompts, both sensor folders). Checked against computations made here: the split files' frame
ids, each folder's calibration parsed from its text, the label files' camera boxes moved into
the LiDAR frame, and the radar points counted inside those boxes.
"""

import math
import os
import os.path as osp
import subprocess
import sys

import numpy as np
import pytest
from mmdet3d.registry import DATASETS
from mmengine.registry import init_default_scope

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.io.safe_load import load_info_file
from tests import REPO
from tests.datasets.box_geometry import calib_matrix, inside, lidar_radar_pipeline

SENSORS = ['radar_5frames', 'lidar']
CLASSES = ['Pedestrian', 'Cyclist', 'Car']
RADAR_FEATURES = ['x', 'y', 'z', 'RCS', 'v_r', 'v_r_compensated', 'time']
LIDAR_FEATURES = ['x', 'y', 'z', 'reflectance']


def create_data(root, out):
    """``t2r create-data --root ROOT --sensors radar_5frames,lidar --no-prompts --out OUT``."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [sys.executable, '-m', 't2r_plugin.cli', 'create-data', '--root', str(root)]
    cmd += ['--sensors', ','.join(SENSORS), '--no-prompts', '--out', str(out)]
    return subprocess.run(cmd, capture_output=True, text=True, env=env)


@pytest.fixture(scope='module')
def converted(vod_set, tmp_path_factory):
    out = tmp_path_factory.mktemp('vod_multi_sensor') / 'lidar-radar5'
    run = create_data(vod_set.root, out)
    assert run.returncode == 0, run.stderr
    for split in ('train', 'val', 'test'):
        assert f'{split}: {out / f"vod_infos_{split}.pkl"}' in run.stdout
    assert 'boxes in the lidar frame' in run.stdout
    return vod_set, out


def label_rows(path):
    """The label file's objects of the benchmark classes: (class, h, w, l, camera x, y, z, ry)."""
    rows = []
    for line in open(path):
        parts = line.split()
        if parts and parts[0] in CLASSES:
            rows.append((parts[0], *map(float, parts[8:15])))
    return rows


def test_one_info_per_frame_with_both_sensors_and_their_calibrations(converted):
    data, out = converted
    root = data.root
    assert sorted(os.listdir(out)) == [f'vod_infos_{s}.pkl' for s in ('test', 'train', 'val')]
    for split in ('train', 'val', 'test'):
        infos = load_info_file(out / f'vod_infos_{split}.pkl')
        meta = infos['metainfo']
        assert meta['dataset'] == 'VoD' and meta['split'] == split
        assert meta['sensors'] == SENSORS and meta['reference_sensor'] == 'lidar'
        # one sample per frame of the split file, in its order (no prompts: no prompt ids)
        assert [i['frame_id'] for i in infos['data_list']] == data.split_ids(split)
        part = 'testing' if split == 'test' else 'training'
        for info in infos['data_list']:
            fid = info['frame_id']
            assert 'prompt' not in info and 'prompt_id' not in info
            assert info['lidar_points'] == dict(
                lidar_path=f'lidar/{part}/velodyne/{fid}.bin', num_pts_feats=4
            )
            entries = info['sensors']
            assert set(entries) == set(SENSORS)
            assert (
                entries['radar_5frames']['lidar_path'] == f'radar_5frames/{part}/velodyne/{fid}.bin'
            )
            assert entries['radar_5frames']['num_pts_feats'] == 7
            assert entries['lidar']['num_pts_feats'] == 4
            for sensor in SENSORS:
                assert osp.isfile(osp.join(root, entries[sensor]['lidar_path']))
            # each folder's own calibration: the sample's (the reference's) and, through
            # lidar2ref, the radar's, both against the calibration files' text
            lidar_cam = calib_matrix(osp.join(root, 'lidar', part, 'calib', fid + '.txt'))
            radar_cam = calib_matrix(osp.join(root, 'radar_5frames', part, 'calib', fid + '.txt'))
            ref_cam = np.asarray(info['images']['CAM2']['lidar2cam'])
            assert np.allclose(ref_cam, lidar_cam, atol=1e-9)
            assert not np.allclose(radar_cam, lidar_cam, atol=1e-3)  # two different mounts
            assert np.allclose(
                ref_cam @ entries['radar_5frames']['lidar2ref'], radar_cam, atol=1e-9
            )
            assert np.allclose(entries['lidar']['lidar2ref'], np.eye(4), atol=1e-9)
            if split == 'test':  # testing/ has no label_2
                assert not info.get('instances')
                continue
            label = osp.join(root, 'lidar', part, 'label_2', fid + '.txt')
            want = label_rows(label)
            assert want == label_rows(label.replace('/lidar/', '/radar_5frames/'))
            got = [i for i in info['instances'] if i['name'] in CLASSES]
            assert [i['name'] for i in got] == [w[0] for w in want]


def test_the_boxes_are_in_the_lidar_frame_and_hold_the_radar_points(converted):
    init_default_scope('mmdet3d')
    data, out = converted
    pipeline = lidar_radar_pipeline(meta_keys=('frame_id',))
    dataset = DATASETS.build(
        dict(
            type='VoDDataset',
            data_root=data.root,
            ann_file=str(out / 'vod_infos_train.pkl'),
            pipeline=pipeline,
            metainfo=dict(classes=CLASSES),
        )
    )
    assert len(dataset) == len(data.split_ids('train'))
    right = wrong = boxes_seen = 0
    for i in range(len(dataset)):
        sample = dataset[i]
        fid = sample['data_samples'].metainfo['frame_id']
        boxes = sample['data_samples'].gt_instances_3d.bboxes_3d.tensor.numpy()
        # the label file's camera bottom centres, moved into the LiDAR frame here
        rows = label_rows(osp.join(data.root, 'lidar', 'training', 'label_2', fid + '.txt'))
        cam2lidar = np.linalg.inv(
            calib_matrix(osp.join(data.root, 'lidar', 'training', 'calib', fid + '.txt'))
        )
        centres = np.array([r[4:7] for r in rows], dtype=np.float64).reshape(-1, 3)
        want = centres @ cam2lidar[:3, :3].T + cam2lidar[:3, 3]
        assert np.allclose(boxes[:, :3], want, atol=1e-3), fid
        sizes = np.array([(r[3], r[2], r[1]) for r in rows]).reshape(-1, 3)  # l, w, h
        assert np.allclose(boxes[:, 3:6], sizes, atol=1e-4), fid
        boxes_seen += len(boxes)
        radar = sample['inputs']['points_radar'].numpy()
        right += inside(radar, boxes).any(1).sum()
        raw = np.fromfile(
            osp.join(data.root, 'radar_5frames', 'training', 'velodyne', fid + '.bin'), np.float32
        ).reshape(-1, 7)
        wrong += inside(raw, boxes).any(1).sum()  # the radar frame taken for the LiDAR's
        assert np.array_equal(radar[:, 3:], raw[:, 3:])  # RCS, velocities, time as measured
    assert boxes_seen > 10
    assert right > 50 and right > 2 * wrong, (right, wrong)


def one_line_error(run):
    assert run.returncode == 2, (run.returncode, run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    return lines[0]


def test_no_prompts_folders_that_disagree_are_errors_naming_both_files(vod_set, tmp_path):
    """A frame in one folder only (its point, label or calibration file, or its split-file
    line) or with labels that differ between the folders: exit status 2, one line naming both
    files, nothing written."""
    copy = vod_set.copy_to(tmp_path / 'vod')
    fid = copy.split_ids('train')[0]

    def path(sensor, kind, ext):
        return osp.join(copy.root, sensor, 'training', kind, fid + ext)

    out = tmp_path / 'out'
    lidar_bin, radar_bin = (
        path('lidar', 'velodyne', '.bin'),
        path('radar_5frames', 'velodyne', '.bin'),
    )
    moved = str(tmp_path / 'aside.bin')
    os.replace(lidar_bin, moved)
    message = one_line_error(create_data(copy.root, out))
    assert radar_bin in message and lidar_bin in message, message
    assert not out.exists()
    os.replace(moved, lidar_bin)

    # the frame in the radar folder's split file only
    split_file = copy.split_file('train', sensor='lidar')
    ids = open(split_file).read().split()
    with open(split_file, 'w') as f:
        f.write('\n'.join(i for i in ids if i != fid) + '\n')
    message = one_line_error(create_data(copy.root, out))
    assert radar_bin in message and lidar_bin in message, message
    assert not out.exists()
    with open(split_file, 'w') as f:
        f.write('\n'.join(ids) + '\n')
    # the frame's label or calibration file in the radar folder only
    for kind, ext in (('label_2', '.txt'), ('calib', '.txt')):
        lidar_file, radar_file = path('lidar', kind, ext), path('radar_5frames', kind, ext)
        os.replace(lidar_file, moved)
        message = one_line_error(create_data(copy.root, out))
        assert radar_file in message and lidar_file in message, (kind, message)
        assert not out.exists()
        os.replace(moved, lidar_file)
    assert create_data(copy.root, out).returncode == 0  # restored: it converts

    out = tmp_path / 'out2'
    lidar_label, radar_label = (
        path('lidar', 'label_2', '.txt'),
        path('radar_5frames', 'label_2', '.txt'),
    )
    lines = open(lidar_label).read().splitlines()
    assert lines, 'the frame needs a label to change'
    parts = lines[0].split()
    parts[13] = f'{float(parts[13]) + 2.0:.2f}'  # the first object 2 m further in z
    with open(lidar_label, 'w') as f:
        f.write('\n'.join([' '.join(parts), *lines[1:]]) + '\n')
    message = one_line_error(create_data(copy.root, out))
    assert 'instances differ between' in message
    assert lidar_label in message and radar_label in message, message
    assert not out.exists()

    with open(lidar_label, 'w') as f:  # an object the radar folder's label lacks
        f.write('\n'.join([*lines, lines[0]]) + '\n')
    message = one_line_error(create_data(copy.root, out))
    assert lidar_label in message and radar_label in message, message
    assert not out.exists()


#: The shipped VoD early-fusion config (one cloud of both sensors, 10 features).
EARLY_FUSION_CONFIG = (
    REPO / 'configs/vod/pointpillars_hv_secfpn_early-fusion_4xb4-cosine-80e_vod-lidar-radar5.py'
)


@pytest.mark.slow
def test_early_fusion_pointpillars_trains_and_validates_on_the_conversion(converted, tmp_path):
    """The shipped early-fusion config, as shipped but for the data root and a 2-iteration
    loop, on the ``--sensors --no-prompts`` conversion."""
    from t2r_plugin.testing import load_config, train_and_validate_briefly

    data, out = converted
    root = tmp_path / 'vod'
    # the config names lidar-radar5/vod_infos_*.pkl under the data root: a root of links
    root.mkdir()
    for sensor in SENSORS:
        os.symlink(osp.join(data.root, sensor), root / sensor)
    os.symlink(out, root / 'lidar-radar5')
    cfg = load_config(EARLY_FUSION_CONFIG)
    assert cfg.model.voxel_encoder.in_channels == 3 + 4 + 1 + 2
    cfg.data_root = str(root) + '/'
    init_default_scope('mmdet3d')
    sample = DATASETS.build(dict(cfg.train_dataloader.dataset, data_root=cfg.data_root))[0]
    points = sample['inputs']['points'].numpy()
    assert points.shape[1] == 10
    assert points[:, 8].sum() > 0 and points[:, 9].sum() > 0  # both sensors in the cloud
    runner = train_and_validate_briefly(cfg, tmp_path / 'work', 'early_fusion')
    losses = runner.message_hub.get_scalar('train/loss').data[0]
    assert len(losses) == 2 and all(math.isfinite(v) for v in losses)
    value = runner.message_hub.log_scalars['val/VoD/EAA/mAP_3d_R11'].current()
    assert 0 <= value <= 100
