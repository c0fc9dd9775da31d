"""Every bad input of the data path (missing, empty or malformed files) gives an error naming
the file and the problem, or a documented, counted skip."""

import json
import os
import os.path as osp
import re

import numpy as np
import pytest

from t2r_plugin.datasets.vod_converter import convert_split, create_info_files, read_manifest
from t2r_plugin.errors import InvalidInputError

SENSOR = 'radar_5frames'


def _path(root, kind, fid, ext='.txt'):
    return osp.join(root, SENSOR, 'training', kind, fid + ext)


def _release(root):
    """Use the one-prompt-per-frame layout (no manifest)."""
    os.remove(osp.join(root, 'prompts.jsonl'))
    return root


def _convert(root, tmp_path, **kwargs):
    return create_info_files(root, SENSOR, str(tmp_path / 'out'), **kwargs)


def _frame_in_train(root):
    with open(osp.join(root, SENSOR, 'ImageSets', 'train.txt')) as f:
        return f.read().split()[0]


def _raises(path, problem):
    return pytest.raises(InvalidInputError, match=re.escape(path) + '.*' + problem)


@pytest.mark.parametrize(
    'kind, ext, problem',
    [
        ('velodyne', '.bin', 'point file not found'),
        ('calib', '.txt', 'calibration file not found'),
        ('label_2', '.txt', 'label file not found'),
        ('prompt', '.txt', 'prompt file not found'),
    ],
)
def test_missing_file(synthetic_set_copy, tmp_path, kind, ext, problem):
    _release(synthetic_set_copy.root)
    fid = _frame_in_train(synthetic_set_copy.root)
    path = _path(synthetic_set_copy.root, kind, fid, ext)
    os.remove(path)
    with _raises(path, problem):
        _convert(synthetic_set_copy.root, tmp_path)


def test_empty_prompt_file(synthetic_set_copy, tmp_path):
    _release(synthetic_set_copy.root)
    path = _path(synthetic_set_copy.root, 'prompt', _frame_in_train(synthetic_set_copy.root))
    with open(path, 'w') as f:
        f.write('  \n\n')
    with _raises(path, 'empty prompt file'):
        _convert(synthetic_set_copy.root, tmp_path)


def test_empty_point_cloud(synthetic_set_copy, tmp_path):
    root = synthetic_set_copy.root
    path = _path(root, 'velodyne', _frame_in_train(root), '.bin')
    open(path, 'wb').close()
    with _raises(path, r'empty point cloud \(0 points\)'):
        _convert(synthetic_set_copy.root, tmp_path)


@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf])
def test_nonfinite_points(synthetic_set_copy, tmp_path, bad):
    root = synthetic_set_copy.root
    path = _path(root, 'velodyne', _frame_in_train(root), '.bin')
    pts = np.fromfile(path, dtype=np.float32).reshape(-1, 7)
    pts[3, 4] = bad
    pts.tofile(path)
    with _raises(path, '1 of .* points hold NaN or inf'):
        _convert(synthetic_set_copy.root, tmp_path)


def test_bin_size_not_multiple_of_features(synthetic_set_copy, tmp_path):
    root = synthetic_set_copy.root
    path = _path(root, 'velodyne', _frame_in_train(root), '.bin')
    with open(path, 'ab') as f:
        f.write(b'\0' * 8)  # two stray floats
    with _raises(path, r'not a multiple of 7 features x 4 bytes \(28\)'):
        _convert(synthetic_set_copy.root, tmp_path)
    # Also with the size-only check.
    with _raises(path, 'not a multiple'):
        _convert(synthetic_set_copy.root, tmp_path, validate_points=False)


@pytest.mark.parametrize(
    'line, problem',
    [
        ('Car 0.00 0 1.2 10 20 30 40 1.5 1.8', 'malformed KITTI label line with 10 columns'),
        ('Car 0.00 0 1.2 10 20 30 40 1.5 1.8 4.2 1.0 1.6 twelve 1.5', "column 'z' is not a number"),
        ('Car 0.00 0 1.2 10 20 30 40 1.5 1.8 4.2 1.0 nan 12.0 1.5', 'NaN or inf'),
        ('Car 0.00 0 1.2 10 20 30 40 -1.5 1.8 4.2 1.0 1.6 12.0 1.5', r'box size .* must be > 0'),
    ],
)
def test_malformed_label_lines(synthetic_set_copy, tmp_path, line, problem):
    _release(synthetic_set_copy.root)
    path = _path(synthetic_set_copy.root, 'label_2', _frame_in_train(synthetic_set_copy.root))
    with open(path, 'a') as f:
        f.write(line + '\n')
    with open(path) as f:
        lineno = len(f.read().splitlines())
    with _raises(f'{path}:{lineno}', problem):
        _convert(synthetic_set_copy.root, tmp_path)


def test_malformed_label_line_in_manifest(synthetic_set_copy, tmp_path):
    manifest = str(tmp_path / 'm.jsonl')
    with open(manifest, 'w') as f:
        f.write(
            json.dumps(
                dict(
                    frame=_frame_in_train(synthetic_set_copy.root),
                    prompt='the car',
                    objects=['Car 1 2 3'],
                )
            )
            + '\n'
        )
    with _raises(f'{manifest}:1 object 0', 'malformed KITTI label line with 4 columns'):
        _convert(synthetic_set_copy.root, tmp_path, manifest=manifest)


def test_unknown_class_name(synthetic_set_copy, tmp_path):
    _release(synthetic_set_copy.root)
    path = _path(synthetic_set_copy.root, 'label_2', _frame_in_train(synthetic_set_copy.root))
    with open(path) as f:
        lines = f.read().splitlines()
    lines[0] = 'Spaceship' + lines[0][lines[0].index(' ') :]
    with open(path, 'w') as f:
        f.write('\n'.join(lines) + '\n')
    with _raises(path, "unknown class name 'Spaceship'"):
        _convert(synthetic_set_copy.root, tmp_path)
    # Documented fallback: keep it as an ignored (label -1) instance.
    root = synthetic_set_copy.root
    result = convert_split(root, SENSOR, [_frame_in_train(root)], unknown_classes='ignore')
    inst = result.data_list[0]['instances'][0]
    assert inst['name'] == 'Spaceship' and inst['bbox_label'] == -1
    assert result.ignored_instances == 1


def test_frames_listed_but_absent_are_counted_skips(synthetic_set_copy, tmp_path):
    split = synthetic_set_copy.split_file('train')
    with open(split) as f:
        ids = f.read().split()
    with open(split, 'w') as f:
        f.write('\n'.join(ids + ['99998', '99999']) + '\n')
    result = convert_split(
        synthetic_set_copy.root,
        SENSOR,
        ids + ['99998', '99999'],
        read_manifest(osp.join(synthetic_set_copy.root, 'prompts.jsonl')),
    )
    assert result.skipped_frames == ['99998', '99999']
    assert {d['frame_id'] for d in result.data_list} == set(ids)
    written = _convert(synthetic_set_copy.root, tmp_path)  # logs the skip, still writes the split
    assert 'train' in written
    with pytest.raises(
        InvalidInputError, match='frame 99998 is listed in the split but has no files'
    ):
        _convert(synthetic_set_copy.root, tmp_path, missing_frames='error')


@pytest.mark.parametrize(
    'content, problem',
    [
        (
            'P2: 1 2 3\nR0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: ' + ' '.join(['0'] * 12),
            'P2 has 3 values, expected 12',
        ),
        (
            'P2: 1 0 0 0 0 1 0 0 0 0 1 0\nTr_velo_to_cam: 1 0 0 0 0 1 0 0 0 0 1 0',
            'calibration lacks R0_rect',
        ),
        ('P2: ' + ' '.join(['x'] * 12), 'P2 holds a non-numeric value'),
        ('garbage line', 'expected "KEY: values"'),
    ],
)
def test_malformed_calibration(synthetic_set_copy, tmp_path, content, problem):
    path = _path(synthetic_set_copy.root, 'calib', _frame_in_train(synthetic_set_copy.root))
    with open(path, 'w') as f:
        f.write(content + '\n')
    with _raises(path, problem):
        _convert(synthetic_set_copy.root, tmp_path)


@pytest.mark.parametrize(
    'line, problem',
    [
        ('{"frame": "00000", "prompt": "the car"', 'not valid JSON'),
        ('{"frame": "00000", "objects": []}', 'missing key.*prompt'),
        ('{"frame": "00000", "prompt": "  ", "objects": []}', 'empty prompt'),
        ('{"frame": "00000", "prompt": "the car", "objects": [1.5]}', 'list of label lines'),
        (
            '{"frame": "00000", "prompt": "the car", "objects": [], "tags": ["size"]}',
            'unknown prompt tags',
        ),
        ('[1, 2]', 'expected a JSON object'),
    ],
)
def test_malformed_manifest(tmp_path, line, problem):
    manifest = str(tmp_path / 'm.jsonl')
    with open(manifest, 'w') as f:
        f.write('\n' + line + '\n')
    with _raises(f'{manifest}:2', problem):
        read_manifest(manifest)


def test_manifest_index_out_of_range(synthetic_set_copy, tmp_path):
    fid = _frame_in_train(synthetic_set_copy.root)
    manifest = str(tmp_path / 'm.jsonl')
    with open(manifest, 'w') as f:
        f.write(json.dumps(dict(frame=fid, prompt='the car', objects=[40])) + '\n')
    with _raises(f'{manifest}:1', 'object index 40 out of range'):
        _convert(synthetic_set_copy.root, tmp_path, manifest=manifest)


def test_missing_root_sensor_and_manifest(synthetic_set_copy, tmp_path):
    with _raises(str(tmp_path / 'nowhere'), 'dataset root not found'):
        create_info_files(str(tmp_path / 'nowhere'), SENSOR, str(tmp_path / 'o'))
    with _raises(synthetic_set_copy.root, "no 'lidar' sensor folder"):
        create_info_files(synthetic_set_copy.root, 'lidar', str(tmp_path / 'o'))
    with pytest.raises(InvalidInputError, match="unknown sensor 'sonar'"):
        create_info_files(synthetic_set_copy.root, 'sonar', str(tmp_path / 'o'))
    with _raises(str(tmp_path / 'none.jsonl'), 'manifest file not found'):
        create_info_files(
            synthetic_set_copy.root,
            SENSOR,
            str(tmp_path / 'o'),
            manifest=str(tmp_path / 'none.jsonl'),
        )
