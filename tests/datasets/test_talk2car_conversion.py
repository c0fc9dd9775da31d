"""``t2r create-data --dataset talk2car``: nuScenes + Talk2Car commands -> info files.

The nuScenes tables, LiDAR files and command files are written on the fly
(:func:`~t2r_plugin.datasets.synthetic.talk2car.write_talk2car_set`); every geometric claim is
checked against the nuScenes devkit itself (``NuScenes.get_sample_data``, ``box_velocity``).
"""

import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.geometry_utils import BoxVisibility

from t2r_plugin.datasets.synthetic.talk2car import write_talk2car_set
from t2r_plugin.datasets.talk2car_converter import (
    DETECTION_CLASSES,
    create_talk2car_infos,
    info_file_name,
    pose_matrix,
)
from tests import REPO
from tests.cli_helpers import run_light


@pytest.fixture(scope='module')
def talk2car(talk2car_set, talk2car_infos):
    """The session's synthetic nuScenes root with command files, its info files and the devkit
    on it."""
    dataset = talk2car_set
    nusc = NuScenes(version=dataset.version, dataroot=dataset.root, verbose=False)
    infos = {split: pickle.load(open(path, 'rb')) for split, path in talk2car_infos.items()}
    return dataset, infos, nusc


def turned_by_10_degrees(rotation):
    """The quaternion (as strings) turned 10 degrees about the camera's vertical axis."""
    from pyquaternion import Quaternion

    turned = Quaternion(axis=[0, 1, 0], degrees=10) * Quaternion([float(v) for v in rotation])
    return [str(v) for v in turned.elements]


def commands(path):
    return json.loads(Path(path).read_text())['commands']


def copy_of(dataset, tmp_path):
    root = tmp_path / 'nuscenes'
    shutil.copytree(dataset.root, root)
    return root, root / 'commands'


def devkit_lidar_box(nusc, sample_token, box_token):
    sample = nusc.get('sample', sample_token)
    _, boxes, _ = nusc.get_sample_data(sample['data']['LIDAR_TOP'], selected_anntokens=[box_token])
    return boxes[0]


def test_one_sample_per_command_with_the_metainfo(talk2car):
    dataset, infos, _ = talk2car
    assert set(infos) == {'train', 'val', 'test'}
    for split, data in infos.items():
        meta = data['metainfo']
        assert meta['dataset'] == 'Talk2Car' and meta['split'] == split
        assert meta['classes'] == list(DETECTION_CLASSES)
        assert meta['data_root'] == os.path.abspath(dataset.root)
        cmds = commands(dataset.command_files[split])
        assert [d['prompt'] for d in data['data_list']] == [c['command'] for c in cmds]
        assert [d['prompt_id'] for d in data['data_list']] == [c['command_token'] for c in cmds]
        assert [d['sample_idx'] for d in data['data_list']] == list(range(len(cmds)))
        # several commands share a frame: same LiDAR file, each its own sample
        frames = [d['token'] for d in data['data_list']]
        assert len(set(frames)) < len(frames)


def test_referent_is_the_devkits_lidar_frame_box(talk2car):
    dataset, infos, nusc = talk2car
    checked = 0
    for split in ('train', 'val'):
        for info, cmd in zip(
            infos[split]['data_list'], commands(dataset.command_files[split]), strict=True
        ):
            (inst,) = info['instances']
            assert inst['box_token'] == cmd['box_token'] and inst['category'] == cmd['obj_name']
            box = devkit_lidar_box(nusc, info['token'], cmd['box_token'])
            length_width_height = [box.wlh[1], box.wlh[0], box.wlh[2]]
            expected = [*box.center, *length_width_height, box.orientation.yaw_pitch_roll[0]]
            np.testing.assert_allclose(inst['bbox_3d'], expected, atol=1e-6)
            # velocity: the devkit's global estimate, rotated into the LiDAR frame
            sample = nusc.get('sample', info['token'])
            lidar = nusc.get('sample_data', sample['data']['LIDAR_TOP'])
            cs = nusc.get('calibrated_sensor', lidar['calibrated_sensor_token'])
            pose = nusc.get('ego_pose', lidar['ego_pose_token'])
            rot = pose_matrix(pose['rotation'], [0, 0, 0]) @ pose_matrix(cs['rotation'], [0, 0, 0])
            velocity = np.nan_to_num(nusc.box_velocity(cmd['box_token']))
            np.testing.assert_allclose(inst['velocity'], (rot[:3, :3].T @ velocity)[:2], atol=1e-6)
            name = inst['name']
            assert inst['bbox_label_3d'] == (
                DETECTION_CLASSES.index(name) if name in DETECTION_CLASSES else -1
            )
            checked += 1
    assert checked == 12
    # the synthetic commands also refer to classes outside the 10 detection classes
    names = {d['instances'][0]['name'] for s in ('train', 'val') for d in infos[s]['data_list']}
    assert names - set(DETECTION_CLASSES) and names & set(DETECTION_CLASSES)


def test_command_box_is_the_front_camera_frame_box(talk2car):
    """The release's box convention, which the converter's cross-check relies on."""
    dataset, _, nusc = talk2car
    for cmd in commands(dataset.command_files['val']):
        _, boxes, _ = nusc.get_sample_data(
            cmd['sample_token'],
            box_vis_level=BoxVisibility.NONE,
            selected_anntokens=[cmd['box_token']],
        )
        np.testing.assert_allclose(boxes[0].center, cmd['translation'], atol=1e-9)
        q = np.array([float(v) for v in cmd['rotation']])
        assert abs(abs(float(np.dot(q, boxes[0].orientation.elements))) - 1) < 1e-9


def test_sweeps_and_calibration(talk2car):
    dataset, infos, nusc = talk2car
    info = infos['train']['data_list'][-1]
    sample = nusc.get('sample', info['token'])
    lidar = nusc.get('sample_data', sample['data']['LIDAR_TOP'])
    assert info['lidar_points']['lidar_path'] == os.path.basename(lidar['filename'])
    assert info['lidar_points']['num_pts_feats'] == 5
    assert info['timestamp'] == sample['timestamp'] / 1e6
    # every earlier sweep, newest first, up to max_sweeps
    chain, rec = [], lidar
    while rec['prev'] and len(chain) < 10:
        rec = nusc.get('sample_data', rec['prev'])
        chain.append(rec)
    assert [s['sample_data_token'] for s in info['lidar_sweeps']] == [r['token'] for r in chain]
    # lidar2sensor inverts sweep -> key frame: a static ground point lands where it was
    sweep = info['lidar_sweeps'][0]
    lidar2sensor = np.asarray(sweep['lidar_points']['lidar2sensor'])
    rec = nusc.get('sample_data', sweep['sample_data_token'])

    def lidar_to_global(record):
        cs = nusc.get('calibrated_sensor', record['calibrated_sensor_token'])
        pose = nusc.get('ego_pose', record['ego_pose_token'])
        return pose_matrix(pose['rotation'], pose['translation']) @ pose_matrix(
            cs['rotation'], cs['translation']
        )

    point = np.array([3.0, 12.0, -1.84, 1.0])  # on the ground, in the sweep's frame
    want = np.linalg.inv(lidar_to_global(lidar)) @ lidar_to_global(rec) @ point
    np.testing.assert_allclose(np.linalg.inv(lidar2sensor) @ point, want, atol=1e-9)
    cam = info['images']['CAM_FRONT']
    assert cam['sample_data_token'] == sample['data']['CAM_FRONT']
    np.testing.assert_allclose(
        np.asarray(cam['lidar2img']), np.asarray(cam['cam2img']) @ np.asarray(cam['lidar2cam'])
    )


def test_test_commands_have_no_instances(talk2car):
    _, infos, _ = talk2car
    assert all(d['instances'] == [] for d in infos['test']['data_list'])


def test_sample_tokens_may_name_samples(talk2car, tmp_path):
    """The README's reading of ``sample_token`` (a sample) gives the same infos."""
    dataset, infos, _ = talk2car
    other = write_talk2car_set(tmp_path / 'nus', seed=3, sample_token_field='sample')
    written = create_talk2car_infos(
        other.root, other.commands_dir, str(tmp_path / 'o'), other.version
    )
    data = pickle.load(open(written['val'], 'rb'))['data_list']
    for a, b in zip(data, infos['val']['data_list'], strict=True):
        assert a['instances'] == b['instances'] and a['token'] == b['token']


def test_json_infos_hold_the_same_content(talk2car, tmp_path):
    dataset, infos, _ = talk2car
    written = create_talk2car_infos(
        dataset.root, dataset.commands_dir, str(tmp_path), dataset.version, info_format='json'
    )
    assert written['val'].endswith('talk2car_infos_val.json')
    assert json.loads(Path(written['val']).read_text()) == json.loads(json.dumps(infos['val']))


@pytest.mark.parametrize(
    'change, message',
    [
        (dict(translation=lambda t: [t[0] + 0.5, t[1], t[2]]), 'centre is 0.500 m from'),
        (dict(size=lambda s: [s[0], s[1] * 1.2, s[2]]), 'its size .* differs'),
        (dict(rotation=turned_by_10_degrees), 'its rotation differs by 10.00 deg'),
        (dict(box_token=lambda t: 'f' * 32), 'is not a nuScenes annotation'),
        (dict(obj_name=lambda n: 'vehicle.bicycle'), "disagrees with the annotation's category"),
        (dict(sample_token=lambda t: '0' * 32), 'neither a nuScenes sample nor a sample_data'),
        (dict(scene_token=lambda t: 'e' * 32), 'disagrees with the scene'),
    ],
)
def test_bad_commands_are_named_and_nothing_is_written(talk2car, tmp_path, change, message):
    dataset, _, _ = talk2car
    root, cmd_dir = copy_of(dataset, tmp_path)
    out = tmp_path / 'out'
    out.mkdir()
    (out / info_file_name('train')).write_bytes(b'previous')
    path = cmd_dir / 'val_commands.json'
    data = json.loads(path.read_text())
    key, fn = next(iter(change.items()))
    data['commands'][1][key] = fn(data['commands'][1][key])
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message) as err:
        create_talk2car_infos(str(root), str(cmd_dir), str(out), dataset.version)
    assert str(err.value).startswith(f'{path}: commands[1]: ')
    # the train split converted fine, but nothing was written: the earlier file is intact
    assert (out / info_file_name('train')).read_bytes() == b'previous'
    assert sorted(p.name for p in out.iterdir()) == [info_file_name('train')]


def test_missing_lidar_file_and_missing_input(talk2car, tmp_path):
    dataset, infos, _ = talk2car
    root, cmd_dir = copy_of(dataset, tmp_path)
    lidar = next((root / 'samples' / 'LIDAR_TOP').iterdir())
    lidar.unlink()
    with pytest.raises(ValueError, match=f'{lidar}: point file not found'):
        create_talk2car_infos(str(root), str(cmd_dir), str(tmp_path / 'o'), dataset.version)
    with pytest.raises(ValueError, match='no Talk2Car command file'):
        create_talk2car_infos(str(root), str(root / 'maps'), str(tmp_path / 'o'), dataset.version)
    with pytest.raises(ValueError, match="no nuScenes tables of version 'v1.0-trainval'"):
        create_talk2car_infos(str(root), str(cmd_dir), str(tmp_path / 'o'))


def test_command_line_is_light_and_reports_bad_input_in_one_line(talk2car, tmp_path):
    dataset, infos, _ = talk2car
    out = tmp_path / 'out'
    args = ['create-data', '--dataset', 'talk2car', '--nuscenes-root', dataset.root]
    args += ['--commands', dataset.commands_dir, '--out', str(out)]
    report = run_light(*args, '--nuscenes-version', dataset.version)
    assert report['code'] == 0 and report['heavy'] == []
    assert sorted(p.name for p in out.iterdir()) == [
        info_file_name(s) for s in ('test', 'train', 'val')
    ]
    assert pickle.load(open(out / info_file_name('val'), 'rb')) == infos['val']
    proc = subprocess.run(
        [sys.executable, '-m', 't2r_plugin.cli', *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert proc.returncode == 2
    assert proc.stderr.count('\n') == 1 and 'choose one with --nuscenes-version' in proc.stderr
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            't2r_plugin.cli',
            'create-data',
            '--dataset',
            'talk2car',
            '--out',
            'x',
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert proc.returncode == 2 and 'needs --nuscenes-root and --commands' in proc.stderr
