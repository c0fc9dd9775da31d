"""The info converter: contract of docs/info_format.md, manifest and release layouts."""

import json
import os
import os.path as osp
import shutil

import mmengine
import numpy as np
import pytest

from t2r_plugin.datasets.vod_converter import convert_split, create_info_files, read_manifest
from t2r_plugin.io.kitti import read_calib, read_label_file

SENSOR = 'radar_5frames'
INFO_KEYS = {
    'sample_idx',
    'frame_id',
    'prompt_id',
    'prompt',
    'prompt_tags',
    'lidar_points',
    'images',
    'calib',
    'instances',
}
INSTANCE_KEYS = {
    'name',
    'bbox',
    'bbox_label',
    'bbox_label_3d',
    'bbox_3d',
    'truncated',
    'occluded',
    'alpha',
    'score',
}


def test_contract(synthetic_set):
    assert set(synthetic_set.infos) == {'train', 'val', 'test'}
    with open(osp.join(synthetic_set.root, 'prompts.jsonl')) as f:
        manifest = [json.loads(line) for line in f]
    total = 0
    for split, path in synthetic_set.infos.items():
        assert osp.basename(path) == f'talk2radar_infos_{split}.pkl'
        data = mmengine.load(path)
        meta = data['metainfo']
        assert meta == dict(
            dataset='Talk2Radar',
            info_version='1.0',
            sensor=SENSOR,
            classes=['Pedestrian', 'Cyclist', 'Car'],
            data_root=osp.abspath(synthetic_set.root),
            split=split,
            has_labels=split != 'test',
        )
        part = 'testing' if split == 'test' else 'training'
        assert data['data_list'] and {d['frame_id'] for d in data['data_list']} == set(
            synthetic_set.split_ids(split)
        )
        for i, info in enumerate(data['data_list']):
            assert set(info) == INFO_KEYS
            assert info['sample_idx'] == i
            assert info['prompt_id'].startswith(info['frame_id'] + '_')
            fid = info['frame_id']
            assert info['lidar_points'] == dict(
                num_pts_feats=7, lidar_path=f'{SENSOR}/{part}/velodyne/{fid}.bin'
            )
            cam = info['images']['CAM2']
            assert cam['img_path'] == f'{SENSOR}/{part}/image_2/{fid}.jpg'
            assert (cam['height'], cam['width']) == (1216, 1936)  # read from the JPEG
            calib = read_calib(osp.join(synthetic_set.root, SENSOR, part, 'calib', fid + '.txt'))
            r0 = np.eye(4)
            r0[:3, :3] = calib['R0_rect']
            tr = np.eye(4)
            tr[:3, :4] = calib['Tr_velo_to_cam']
            np.testing.assert_allclose(cam['lidar2cam'], r0 @ tr)
            np.testing.assert_allclose(np.asarray(cam['cam2img'])[:3], calib['P2'])
            np.testing.assert_allclose(cam['cam2img'][3], [0, 0, 0, 1])
            np.testing.assert_allclose(
                cam['lidar2img'], np.asarray(cam['cam2img']) @ np.asarray(cam['lidar2cam'])
            )
            np.testing.assert_allclose(info['calib']['P2'], calib['P2'])
            for inst in info['instances']:
                assert set(inst) == INSTANCE_KEYS
                assert (
                    inst['bbox_label']
                    == inst['bbox_label_3d']
                    == ['Pedestrian', 'Cyclist', 'Car'].index(inst['name'])
                )
            k = int(info['prompt_id'].split('_')[1])
            entry = [e for e in manifest if e['frame'] == fid][k]
            assert info['prompt'] == entry['prompt'] and info['prompt_tags'] == entry['tags']
            assert len(info['instances']) == len(entry['objects'])
            assert bool(info['instances']) == (split != 'test')  # test frames: no labels
        total += len(data['data_list'])
    assert total == len(manifest)  # one sample per manifest prompt


def test_bbox_3d_is_kitti_reordered(synthetic_set):
    data = mmengine.load(synthetic_set.infos['train'])
    info = next(d for d in data['data_list'] if d['prompt_id'].endswith('_0'))
    labels = read_label_file(
        osp.join(synthetic_set.root, SENSOR, 'training', 'label_2', info['frame_id'] + '.txt')
    )
    for obj, inst in zip(labels, info['instances'], strict=True):
        height, width, length = obj.dimensions
        assert inst['bbox_3d'] == pytest.approx(
            [*obj.location, length, height, width, obj.rotation_y]
        )
        assert inst['bbox'] == pytest.approx(obj.bbox)
        assert inst['alpha'] == pytest.approx(obj.alpha)


def test_release_layout_one_prompt_per_frame(synthetic_set, tmp_path):
    root = str(tmp_path / 'data')
    shutil.copytree(synthetic_set.root, root)
    os.remove(osp.join(root, 'prompts.jsonl'))
    written = create_info_files(root, SENSOR, str(tmp_path / 'out'))
    data = mmengine.load(written['val'])
    frames = open(osp.join(root, SENSOR, 'ImageSets', 'val.txt')).read().split()
    assert [d['frame_id'] for d in data['data_list']] == frames
    for info in data['data_list']:
        assert info['prompt_id'] == info['frame_id'] + '_0'
        with open(osp.join(root, SENSOR, 'training', 'prompt', info['frame_id'] + '.txt')) as f:
            assert info['prompt'] == f.read().strip()
        assert len(info['instances']) == len(
            read_label_file(
                osp.join(root, SENSOR, 'training', 'label_2', info['frame_id'] + '.txt')
            )
        )


def test_manifest_indices_inferred_tags_and_ignored_classes(synthetic_set_copy, tmp_path):
    label_path = osp.join(synthetic_set_copy.root, SENSOR, 'training', 'label_2', '00000.txt')
    with open(label_path) as f:
        lines = f.read().splitlines()
    truck = 'truck 0.00 0 -1.50 100 500 300 700 3.0 2.5 8.0 -3.0 1.7 30.0 -1.57'
    manifest = str(tmp_path / 'm.jsonl')
    with open(manifest, 'w') as f:
        f.write(
            json.dumps(
                dict(frame='00000', prompt='The truck 30 m away and the car.', objects=[truck, 0])
            )
            + '\n\n'
        )
        f.write(
            json.dumps(dict(frame=0, prompt='the cars', objects=list(range(len(lines))), tags=[]))
            + '\n'
        )
    other = next(f for f in synthetic_set_copy.split_ids('train') if f != '00000')
    result = convert_split(
        synthetic_set_copy.root, SENSOR, ['00000', other], read_manifest(manifest)
    )
    assert [d['prompt_id'] for d in result.data_list] == ['00000_0', '00000_1']
    assert result.frames_without_prompts == [other]
    first, second = result.data_list
    assert first['prompt_tags'] == ['depth']  # inferred by the keyword rule
    assert second['prompt_tags'] == []
    assert [i['name'] for i in first['instances']][0] == 'truck'
    assert first['instances'][0]['bbox_label'] == -1  # kept as ignored
    assert result.ignored_instances == 1
    assert len(second['instances']) == len(lines)


def test_configured_classes_and_image_shape(synthetic_set_copy, tmp_path):
    from PIL import Image

    fid = synthetic_set_copy.split_ids('train')[0]
    img_dir = osp.join(synthetic_set_copy.root, SENSOR, 'training', 'image_2')
    os.remove(osp.join(img_dir, fid + '.jpg'))
    Image.new('RGB', (64, 32)).save(osp.join(img_dir, fid + '.png'))
    frames = [fid]
    result = convert_split(
        synthetic_set_copy.root,
        SENSOR,
        frames,
        read_manifest(osp.join(synthetic_set_copy.root, 'prompts.jsonl')),
        classes=('Car',),
    )
    cam = result.data_list[0]['images']['CAM2']
    assert cam['img_path'] == f'{SENSOR}/training/image_2/{fid}.png'
    assert (cam['height'], cam['width']) == (32, 64)
    for info in result.data_list:
        for inst in info['instances']:
            assert inst['bbox_label'] == (0 if inst['name'] == 'Car' else -1)


def test_missing_split_file_is_skipped(synthetic_set_copy, tmp_path):
    os.remove(synthetic_set_copy.split_file('test'))
    written = create_info_files(synthetic_set_copy.root, SENSOR, str(tmp_path / 'out'))
    assert set(written) == {'train', 'val'}
    assert not osp.exists(tmp_path / 'out' / 'talk2radar_infos_test.pkl')
