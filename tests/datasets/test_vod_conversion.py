"""The VoD release without prompts: ``t2r synth --no-prompts`` and ``t2r create-data
--no-prompts`` give one sample per frame holding every ``label_2`` object."""

import os
import os.path as osp
import subprocess
import sys

import mmengine
import pytest

from t2r_plugin.cli import main
from t2r_plugin.datasets.synthetic import synthesize_frame
from t2r_plugin.datasets.vod_converter import create_info_files
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import read_label_file

#: Label lines the VoD release has besides the three benchmark classes (a DontCare region, a
#: neighbour class, other VoD classes): kept as ignored instances, label -1.
EXTRA_LINES = (
    'DontCare -1 -1 -10 100.00 500.00 260.00 620.00 -1 -1 -1 -1000 -1000 -1000 -10',
    'Van 0 0 0.10 800.00 560.00 900.00 640.00 2.10 1.90 4.80 2.00 1.70 20.00 0.05',
    'bicycle 0 1 -1.20 300.00 600.00 340.00 660.00 1.00 0.50 1.70 -5.00 1.60 14.00 1.57',
    'rider 0 2 0.30 1200.00 580.00 1240.00 650.00 1.70 0.60 0.60 6.00 1.60 22.00 0.00',
)


def load(path):
    return mmengine.load(path)


def test_release_without_prompts_is_one_sample_per_frame_with_every_object(vod_set):
    assert not osp.exists(osp.join(vod_set.root, 'prompts.jsonl'))
    for part in ('training', 'testing'):
        assert not osp.exists(vod_set.frame_dir('prompt', part))
    assert sorted(vod_set.infos) == ['test', 'train', 'val']
    for split, path in vod_set.infos.items():
        assert osp.basename(path) == f'vod_infos_{split}.pkl'
        info = load(path)
        meta = info['metainfo']
        assert meta['dataset'] == 'VoD' and meta['split'] == split
        assert meta['has_labels'] is (split != 'test')
        ids = vod_set.split_ids(split)
        assert [d['frame_id'] for d in info['data_list']] == ids  # one sample per frame
        assert [d['sample_idx'] for d in info['data_list']] == list(range(len(ids)))
        for d in info['data_list']:
            assert not {'prompt', 'prompt_id', 'prompt_tags'} & set(d)
            if split == 'test':  # testing/ has no label_2
                assert d['instances'] == []
                continue
            # every object of the scene, in label_2 order
            frame = synthesize_frame(int(d['frame_id']), vod_set.seed, vod_set.sensor)
            assert [i['name'] for i in d['instances']] == [o.category for o in frame.objects]
            label_file = osp.join(vod_set.frame_dir('label_2'), d['frame_id'] + '.txt')
            objs = read_label_file(label_file)
            assert [i['bbox_3d'] for i in d['instances']] == [list(o.bbox_3d) for o in objs]
    total = sum(len(load(p)['data_list']) for p in vod_set.infos.values())
    assert total == vod_set.num_frames
    counts = [len(d['instances']) for d in load(vod_set.infos['train'])['data_list']]
    assert sum(counts) > 2 * len(counts)  # whole scenes, not one prompt's referents


def test_same_scenes_as_the_talk2radar_set(vod_set, synthetic_set):
    """``--no-prompts`` changes the labels written, not the scenes: points and calibration are
    the same files, and every prompt's referents are objects of the VoD frame."""
    for kind in ('velodyne', 'calib'):
        for name in sorted(os.listdir(synthetic_set.frame_dir(kind)))[:6]:
            with open(osp.join(synthetic_set.frame_dir(kind), name), 'rb') as a:
                with open(osp.join(vod_set.frame_dir(kind), name), 'rb') as b:
                    assert a.read() == b.read(), name
    vod = {d['frame_id']: d for d in load(vod_set.infos['train'])['data_list']}
    referents = 0
    for sample in load(synthetic_set.infos['train'])['data_list']:
        boxes = [i['bbox_3d'] for i in vod[sample['frame_id']]['instances']]
        for inst in sample['instances']:
            assert inst['bbox_3d'] in boxes
            referents += 1
    assert referents > 0


def test_other_classes_are_kept_as_ignored(vod_set, tmp_path):
    data = vod_set.copy_to(tmp_path / 'vod')
    train = data.split_ids('train')
    for k, frame_id in enumerate(train[:4]):
        with open(osp.join(data.frame_dir('label_2'), frame_id + '.txt'), 'a') as f:
            f.write(''.join(line + '\n' for line in EXTRA_LINES[: k + 1]))
    out = str(tmp_path / 'infos')
    assert (
        main(
            [
                'create-data',
                '--root',
                data.root,
                '--out',
                out,
                '--no-prompts',
                '--sensor',
                'radar_5frames',
            ]
        )
        == 0
    )
    infos = {d['frame_id']: d for d in load(osp.join(out, 'vod_infos_train.pkl'))['data_list']}
    for k, frame_id in enumerate(train):
        instances = infos[frame_id]['instances']
        lines = read_label_file(osp.join(data.frame_dir('label_2'), frame_id + '.txt'))
        assert len(instances) == len(lines)  # box count per frame: every line
        extra = EXTRA_LINES[: k + 1] if k < 4 else ()
        ignored = [i for i in instances if i['bbox_label'] == -1]
        assert [i['name'] for i in ignored] == [line.split()[0] for line in extra]
        assert all(i['bbox_label_3d'] == -1 for i in ignored)
        kept = [i for i in instances if i['bbox_label'] >= 0]
        assert {i['name'] for i in kept} <= {'Pedestrian', 'Cyclist', 'Car'}
    dontcare = infos[train[0]]['instances'][-1]
    assert dontcare['name'] == 'DontCare' and dontcare['bbox'] == [100.0, 500.0, 260.0, 620.0]


def test_cli_writes_a_vod_set_and_refuses_a_manifest(tmp_path):
    root, out = str(tmp_path / 'vod'), str(tmp_path / 'infos')
    env = dict(os.environ, T2R_PROGRESS='0')
    t2r = [sys.executable, '-m', 't2r_plugin.cli']
    run = subprocess.run(
        t2r + ['synth', '--out', root, '--frames', '6', '--no-prompts'],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    run = subprocess.run(
        t2r + ['create-data', '--root', root, '--out', out, '--no-prompts'],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    assert sorted(os.listdir(out)) == [
        'vod_infos_test.pkl',
        'vod_infos_train.pkl',
        'vod_infos_val.pkl',
    ]
    manifest = tmp_path / 'prompts.jsonl'
    manifest.write_text('{"frame": "00000", "prompt": "the car", "objects": []}\n')
    run = subprocess.run(
        t2r
        + [
            'create-data',
            '--root',
            root,
            '--out',
            out,
            '--no-prompts',
            '--manifest',
            str(manifest),
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 2
    assert run.stderr.strip().count('\n') == 0 and 'without prompts (--no-prompts)' in run.stderr


def test_a_missing_label_file_names_the_file(vod_set, tmp_path):
    data = vod_set.copy_to(tmp_path / 'vod')
    frame_id = data.split_ids('val')[0]
    label = osp.join(data.frame_dir('label_2'), frame_id + '.txt')
    os.remove(label)
    with pytest.raises(InvalidInputError, match=rf'{label}: label file not found'):
        create_info_files(data.root, 'radar_5frames', str(tmp_path / 'out'), with_prompts=False)
    assert not osp.exists(tmp_path / 'out')  # nothing written


def test_vod_release_converted_with_prompts_points_at_no_prompts(vod_set, tmp_path, capsys):
    """The VoD release as downloaded (no Talk2Radar prompt/ folders) and no --no-prompts."""
    out = str(tmp_path / 'out')
    code = main(['create-data', '--root', vod_set.root, '--sensor', 'radar_5frames', '--out', out])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert 'prompt file not found' in err[0]
    assert err[0].endswith('no prompt/ folder: for plain VoD detection use --no-prompts')
    assert not osp.exists(out)


def test_a_missing_prompt_file_in_a_prompt_folder_gets_no_vod_hint(release_root, tmp_path):
    """The Talk2Radar release (a prompt/ folder) missing one prompt file: no --no-prompts hint."""
    import shutil

    root = str(tmp_path / 'release')
    shutil.copytree(osp.join(release_root.root, 'radar'), osp.join(root, 'radar'))
    prompt_dir = osp.join(root, 'radar', 'training', 'prompt')
    frame = release_root.split_ids('train')[0]
    os.remove(osp.join(prompt_dir, frame + '.txt'))
    with pytest.raises(InvalidInputError, match=f'{frame}.txt: prompt file not found') as err:
        create_info_files(root, 'radar', str(tmp_path / 'out'))
    assert '--no-prompts' not in str(err.value)
