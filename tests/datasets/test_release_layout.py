"""`t2r create-data` on the release layout: every sensor folder a KITTI root of its own, split
files in the sensor folder or at the root, the test split from testing/ without labels, and a
clear error (exit 2) when nothing can be converted."""

import os
import os.path as osp
import shutil

import mmengine
import pytest

from t2r_plugin.cli import main
from t2r_plugin.datasets.vod_converter import create_info_files
from t2r_plugin.errors import InvalidInputError

SPLITS = ('train', 'val', 'test')
WIDTH = {'lidar': 4}


def _create_data(capsys, *args):
    code = main(['create-data', *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def _infos(out_dir):
    return {
        s: mmengine.load(osp.join(out_dir, f'talk2radar_infos_{s}.pkl'))
        for s in SPLITS
        if osp.exists(osp.join(out_dir, f'talk2radar_infos_{s}.pkl'))
    }


@pytest.mark.parametrize(
    'sensor', ['radar_5frames', 'radar', 'radar_3_scans', 'radar_5_scans', 'lidar']
)
def test_every_sensor_folder_of_the_release_converts(release_root, sensor, tmp_path, capsys):
    out = str(tmp_path / 'infos')
    code, log, err = _create_data(
        capsys, '--root', release_root.root, '--sensor', sensor, '--out', out
    )
    assert code == 0, err
    infos = _infos(out)
    assert set(infos) == set(SPLITS)
    for split in SPLITS:
        split_file = release_root.split_file(split, sensor)
        assert f'{split}: {len(release_root.split_ids(split))} frame ids from {split_file}' in log
        meta, data = infos[split]['metainfo'], infos[split]['data_list']
        labelled = split != 'test'
        part = 'training' if labelled else 'testing'
        assert (meta['sensor'], meta['split'], meta['has_labels']) == (sensor, split, labelled)
        assert meta['data_root'] == osp.abspath(release_root.root)
        assert {d['frame_id'] for d in data} == set(release_root.split_ids(split))
        for info in data:
            fid = info['frame_id']
            assert info['lidar_points'] == dict(
                num_pts_feats=WIDTH.get(sensor, 7),
                lidar_path=f'{sensor}/{part}/velodyne/{fid}.bin',
            )
            assert info['images']['CAM2']['img_path'] == f'{sensor}/{part}/image_2/{fid}.jpg'
            assert info['prompt']
            assert bool(info['instances']) == labelled  # test frames: prompts, no labels


def test_root_may_be_the_sensor_folder(release_root, tmp_path, capsys):
    folder = osp.join(release_root.root, 'lidar')
    out = str(tmp_path / 'infos')
    code, log, err = _create_data(capsys, '--root', folder, '--out', out)  # sensor from the name
    assert code == 0, err
    assert f'info paths are relative to {release_root.root}' in log
    train = _infos(out)['train']
    assert train['metainfo']['sensor'] == 'lidar'
    assert train['metainfo']['data_root'] == osp.abspath(release_root.root)
    assert train['data_list'][0]['lidar_points']['lidar_path'].startswith('lidar/training/')
    # A sensor folder of another sensor: its points have another width.
    code, _, err = _create_data(capsys, '--root', folder, '--sensor', 'radar', '--out', out)
    assert code == 2
    assert f"{folder}: this is the 'lidar' sensor folder, but the sensor given is 'radar'" in err


def test_vod_and_talk2radar_names_of_the_5_scan_folder(release_root, tmp_path):
    root = str(tmp_path / 'vod')
    shutil.copytree(osp.join(release_root.root, 'radar_5_scans'), osp.join(root, 'radar_5_scans'))
    written = create_info_files(root, 'radar_5frames', str(tmp_path / 'infos'))
    info = mmengine.load(written['val'])
    assert info['metainfo']['sensor'] == 'radar_5frames'
    assert info['data_list'][0]['lidar_points']['lidar_path'].startswith('radar_5_scans/')


def _one_sensor_copy(release_root, tmp_path, sensor='radar', root_imagesets=True):
    root = str(tmp_path / 'release')
    shutil.copytree(osp.join(release_root.root, sensor), osp.join(root, sensor))
    shutil.copy(osp.join(release_root.root, 'prompts.jsonl'), root)
    if root_imagesets:
        shutil.copytree(osp.join(release_root.root, 'ImageSets'), osp.join(root, 'ImageSets'))
    return root


def test_split_files_at_the_root_are_accepted(release_root, tmp_path, capsys):
    root = _one_sensor_copy(release_root, tmp_path)
    shutil.rmtree(osp.join(root, 'radar', 'ImageSets'))
    code, log, err = _create_data(capsys, '--root', root, '--sensor', 'radar', '--out', root)
    assert code == 0, err
    for split in SPLITS:
        assert f'frame ids from {osp.join(root, "ImageSets", split + ".txt")}' in log
    assert set(_infos(root)) == set(SPLITS)


def test_the_sensor_folders_split_files_win_and_a_difference_is_logged(
    release_root, tmp_path, capsys
):
    root = _one_sensor_copy(release_root, tmp_path)
    val = osp.join(root, 'ImageSets', 'val.txt')
    with open(val, 'a') as f:
        f.write('00099\n')
    code, log, err = _create_data(capsys, '--root', root, '--sensor', 'radar', '--out', root)
    assert code == 0, err
    sensor_val = osp.join(root, 'radar', 'ImageSets', 'val.txt')
    assert f'warning: val: {sensor_val} and {val} list different frames; using {sensor_val}' in log
    assert f'frame ids from {sensor_val}' in log


def test_no_split_file_anywhere_is_an_error_naming_the_places(release_root, tmp_path, capsys):
    root = _one_sensor_copy(release_root, tmp_path, root_imagesets=False)
    shutil.rmtree(osp.join(root, 'radar', 'ImageSets'))
    out = str(tmp_path / 'infos')
    code, _, err = _create_data(capsys, '--root', root, '--sensor', 'radar', '--out', out)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert 'no split file found' in err
    for split in SPLITS:
        assert osp.join(root, 'radar', 'ImageSets', f'{split}.txt') in err
        assert osp.join(root, 'ImageSets', f'{split}.txt') in err
    assert not osp.exists(out)  # a run that writes nothing creates nothing


def test_some_splits_missing_the_others_are_written(release_root, tmp_path, capsys):
    root = _one_sensor_copy(release_root, tmp_path)
    for folder in (osp.join(root, 'radar', 'ImageSets'), osp.join(root, 'ImageSets')):
        os.remove(osp.join(folder, 'test.txt'))
    code, log, err = _create_data(capsys, '--root', root, '--sensor', 'radar', '--out', root)
    assert code == 0, err
    assert set(_infos(root)) == {'train', 'val'}
    assert 'split "test" missing: not written' in log


def test_nothing_converted_is_an_error(release_root, tmp_path, capsys):
    root = _one_sensor_copy(release_root, tmp_path, root_imagesets=False)
    for k, split in enumerate(SPLITS):
        with open(osp.join(root, 'radar', 'ImageSets', f'{split}.txt'), 'w') as f:
            f.write(f'0999{k}\n')  # listed, but no files anywhere
    out = str(tmp_path / 'infos')
    code, log, err = _create_data(capsys, '--root', root, '--sensor', 'radar', '--out', out)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f'nothing converted from {osp.join(root, "radar")}' in err
    assert f'absent from {osp.join(root, "radar", "training")}' in log
    assert not osp.exists(out)


def test_test_frames_without_prompt_files_are_counted(release_root, tmp_path, capsys):
    root = _one_sensor_copy(release_root, tmp_path)
    os.remove(osp.join(root, 'prompts.jsonl'))  # the release: one prompt file per frame
    shutil.rmtree(osp.join(root, 'radar', 'testing', 'prompt'))
    code, log, err = _create_data(capsys, '--root', root, '--sensor', 'radar', '--out', root)
    assert code == 0, err
    assert set(_infos(root)) == {'train', 'val'}
    n = len(release_root.split_ids('test'))
    assert f'test: {n} frame(s) have no prompt file in {root}/radar/testing/prompt' in log
    assert 'split "test" missing' in log


def test_release_layout_test_split_reads_testing_prompts(release_root, tmp_path):
    root = _one_sensor_copy(release_root, tmp_path)
    os.remove(osp.join(root, 'prompts.jsonl'))
    written = create_info_files(root, 'radar', root)
    data = mmengine.load(written['test'])['data_list']
    assert len(data) == len(release_root.split_ids('test'))
    for info in data:
        path = osp.join(root, 'radar', 'testing', 'prompt', info['frame_id'] + '.txt')
        with open(path) as f:
            assert info['prompt'] == f.read().strip()
        assert info['instances'] == [] and info['prompt_id'] == info['frame_id'] + '_0'


def test_old_layout_test_frames_under_training_are_pointed_out(release_root, tmp_path, capsys):
    """A tree that keeps its test frames in training/ (not the release) loses only the test
    split, and the log says where the frames are."""
    root = _one_sensor_copy(release_root, tmp_path)
    testing = osp.join(root, 'radar', 'testing')
    for kind in os.listdir(testing):
        for name in os.listdir(osp.join(testing, kind)):
            shutil.move(osp.join(testing, kind, name), osp.join(root, 'radar', 'training', kind))
    shutil.rmtree(testing)
    code, log, err = _create_data(capsys, '--root', root, '--sensor', 'radar', '--out', root)
    assert code == 0, err
    assert set(_infos(root)) == {'train', 'val'}
    assert 'they are under training/; the release keeps test frames in testing/' in log


def test_unknown_root_and_sensor(release_root, tmp_path):
    with pytest.raises(InvalidInputError, match='dataset root not found'):
        create_info_files(str(tmp_path / 'nowhere'), 'radar', str(tmp_path / 'o'))
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(InvalidInputError, match=r"no 'radar' sensor folder \(looked for"):
        create_info_files(str(empty), 'radar', str(tmp_path / 'o'))
    root = _one_sensor_copy(release_root, tmp_path)
    with pytest.raises(InvalidInputError, match='it has the sensor folder.* radar: pass --sensor'):
        create_info_files(root, 'lidar', str(tmp_path / 'o'))
    unnamed = str(tmp_path / 'my_sensor')
    shutil.copytree(osp.join(root, 'radar'), unnamed)
    with pytest.raises(InvalidInputError, match="named 'my_sensor', which names no sensor"):
        create_info_files(unnamed, None, str(tmp_path / 'o'))
    assert create_info_files(unnamed, 'radar', str(tmp_path / 'o'))  # named explicitly: fine
