"""`t2r create-data` on hostile input: nothing half-written or lost, no split leakage, refused
calibrations and non-UTF-8 files named by file and line, every OS error one line."""

import json
import os
import os.path as osp

import pytest

from t2r_plugin.cli import main
from t2r_plugin.datasets.vod_converter import read_manifest
from t2r_plugin.errors import InvalidInputError

SENSOR = 'radar_5frames'
SPLITS = ('train', 'val', 'test')


def _run(capsys, root, out, *extra):
    code = main(['create-data', '--root', str(root), '--out', str(out), *extra])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _one_error_line(code, err):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('t2r create-data: error: '), err
    return lines[0]


def _release(root):
    """The one-prompt-per-frame release layout (prompt/ and label_2/ files, no manifest)."""
    os.remove(osp.join(root, 'prompts.jsonl'))


def _file(data, kind, split='train', index=0, ext='.txt'):
    fid = data.split_ids(split)[index]
    part = 'testing' if split == 'test' else 'training'
    return osp.join(data.frame_dir(kind, part), fid + ext)


def _snapshot(folder):
    names = sorted(n for n in os.listdir(folder) if osp.isfile(osp.join(folder, n)))
    return {name: open(osp.join(folder, name), 'rb').read() for name in names}


# ------------------------------------------------------------------ atomic outputs


def test_a_run_failing_in_val_leaves_the_previous_infos_untouched(synthetic_set_copy, capsys):
    data = synthetic_set_copy
    out = osp.join(data.root, SENSOR)  # where the set's infos are
    infos = [osp.basename(p) for p in data.infos.values()]
    before = _snapshot(out)
    # A change that would alter every split, and a broken val frame.
    with open(osp.join(data.root, 'prompts.jsonl'), 'a') as f:
        fid = data.split_ids('train')[0]
        f.write(json.dumps(dict(frame=fid, prompt='the new prompt', objects=[])) + '\n')
    calib = _file(data, 'calib', 'val')
    with open(calib, 'w') as f:
        f.write('P2: 1 2 3\n')
    code, log, err = _run(capsys, data.root, out)
    assert f'{calib}:1: P2 has 3 values' in _one_error_line(code, err)
    assert 'train: 14 frame ids' in log  # train was converted before val failed
    assert _snapshot(out) == before  # old train, val and test infos as they were, no temp file
    assert set(infos) <= set(before)


def test_a_first_run_that_fails_leaves_no_output_folder(synthetic_set_copy, tmp_path, capsys):
    with open(_file(synthetic_set_copy, 'calib', 'test'), 'w') as f:
        f.write('garbage\n')
    out = tmp_path / 'new' / 'infos'
    code, _, err = _run(capsys, synthetic_set_copy.root, out)
    _one_error_line(code, err)
    assert not out.exists()


def test_stale_info_file_of_a_missing_split_is_reported(synthetic_set_copy, capsys):
    data = synthetic_set_copy
    out = osp.join(data.root, SENSOR)
    os.remove(data.split_file('test'))
    code, log, err = _run(capsys, data.root, out)
    assert code == 0, err
    stale = osp.join(out, 'talk2radar_infos_test.pkl')
    assert f'split "test" missing: not written; {stale} is from an earlier run' in log


# ------------------------------------------------------------------ split leakage


def test_frame_listed_twice_in_a_split_is_one_sample_and_a_counted_warning(
    synthetic_set_copy, tmp_path, capsys
):
    import mmengine

    data = synthetic_set_copy
    _release(data.root)
    ids = data.split_ids('train')
    with open(data.split_file('train'), 'w') as f:
        f.write('\n'.join(ids + ids[:2] + ids[:1]) + '\n')
    code, log, err = _run(capsys, data.root, tmp_path)
    assert code == 0, err
    assert (
        f'warning: {data.split_file("train")}: 2 frame(s) listed more than once, converted once: '
        f'{ids[0]}, {ids[1]}' in log
    )
    frames = [
        d['frame_id'] for d in mmengine.load(tmp_path / 'talk2radar_infos_train.pkl')['data_list']
    ]
    assert frames == ids


@pytest.mark.parametrize('other', ['val', 'test'])
def test_frame_in_two_splits_is_an_error_naming_both_files(
    synthetic_set_copy, tmp_path, capsys, other
):
    data = synthetic_set_copy
    leaked = data.split_ids('train')[3]
    with open(data.split_file(other), 'a') as f:
        f.write(leaked + '\n')
    code, _, err = _run(capsys, data.root, tmp_path / 'o')
    line = _one_error_line(code, err)
    assert (
        f'split leakage: 1 frame(s) are listed in both {data.split_file("train")} and '
        f'{data.split_file(other)}: {leaked}' in line
    )
    assert not (tmp_path / 'o').exists()


def test_identical_manifest_repeat_is_one_sample_and_a_counted_warning(
    synthetic_set_copy, tmp_path, capsys
):
    import mmengine

    data = synthetic_set_copy
    manifest = osp.join(data.root, 'prompts.jsonl')
    lines = open(manifest).read().splitlines()
    with open(manifest, 'a') as f:
        f.write(lines[0] + '\n' + lines[1] + '\n')
    repeats = read_manifest(manifest).repeated_lines
    n = len(lines)
    assert repeats == [
        (f'{manifest}:{n + 1}', f'{manifest}:1'),
        (f'{manifest}:{n + 2}', f'{manifest}:2'),
    ]
    code, log, err = _run(capsys, data.root, tmp_path)
    assert code == 0, err
    assert '2 manifest line(s) repeat an earlier line exactly and were used once' in log
    total = sum(
        len(mmengine.load(tmp_path / f'talk2radar_infos_{s}.pkl')['data_list']) for s in SPLITS
    )
    assert total == n


def test_conflicting_manifest_repeat_is_an_error_naming_both_lines(
    synthetic_set_copy, tmp_path, capsys
):
    data = synthetic_set_copy
    manifest = osp.join(data.root, 'prompts.jsonl')
    lines = open(manifest).read().splitlines()
    first = next(i for i, line in enumerate(lines) if json.loads(line)['objects'])
    entry = json.loads(lines[first])
    entry['objects'] = entry['objects'][:-1]  # the same prompt, other referents
    with open(manifest, 'a') as f:
        f.write(json.dumps(entry) + '\n')
    code, _, err = _run(capsys, data.root, tmp_path / 'o')
    line = _one_error_line(code, err)
    assert (
        f'{manifest}:{len(lines) + 1}: frame {entry["frame"]} has this prompt already on '
        f'{manifest}:{first + 1} with other objects or tags (conflicting repeat)' in line
    )


def test_manifest_objects_for_test_frames_are_not_used_and_counted(
    synthetic_set_copy, tmp_path, capsys
):
    import mmengine

    data = synthetic_set_copy
    car = 'Car 0.00 0 -1.57 100 500 300 700 1.5 1.8 4.2 -3.0 1.7 20.0 -1.57'
    fid = data.split_ids('test')[0]
    with open(osp.join(data.root, 'prompts.jsonl'), 'a') as f:
        f.write(json.dumps(dict(frame=fid, prompt='the car on the left', objects=[car])) + '\n')
    code, log, err = _run(capsys, data.root, tmp_path)
    assert code == 0, err
    assert 'the manifest gives 1 object(s) for frames of' in log
    test = mmengine.load(tmp_path / 'talk2radar_infos_test.pkl')['data_list']
    assert any(d['prompt'] == 'the car on the left' for d in test)
    assert all(d['instances'] == [] for d in test)


# ------------------------------------------------------------------ calibration


ZEROS = ' '.join(['0'] * 12)
EYE34 = '1 0 0 0 0 1 0 0 0 0 1 0'
R0 = 'R0_rect: 1 0 0 0 1 0 0 0 1'


@pytest.mark.parametrize(
    'lines, lineno, problem',
    [
        ([f'P2: {EYE34}', f'P2: {ZEROS}', R0, f'Tr_velo_to_cam: {EYE34}'], 2, 'P2 is given twice'),
        ([f'P2: {ZEROS}', R0, f'Tr_velo_to_cam: {EYE34}'], 1, 'P2 is singular'),
        (['P2: ' + ' '.join(['1'] * 12), R0, f'Tr_velo_to_cam: {EYE34}'], 1, 'P2 is singular'),
        ([f'P2: {EYE34}', R0, f'Tr_velo_to_cam: {ZEROS}'], 3, 'Tr_velo_to_cam is singular'),
        ([f'P2: {EYE34}', R0, R0, f'Tr_velo_to_cam: {EYE34}'], 3, 'R0_rect is given twice'),
    ],
)
def test_calibration_refusals_name_file_and_line(
    synthetic_set_copy, tmp_path, capsys, lines, lineno, problem
):
    calib = _file(synthetic_set_copy, 'calib', 'val')
    with open(calib, 'w') as f:
        f.write('\n'.join(lines) + '\n')
    code, _, err = _run(capsys, synthetic_set_copy.root, tmp_path / 'o')
    assert f'{calib}:{lineno}: {problem}' in _one_error_line(code, err)
    assert not (tmp_path / 'o').exists()


# ------------------------------------------------------------------ text encodings


@pytest.mark.parametrize('kind', ['label_2', 'prompt'])
def test_non_utf8_label_and_prompt_files_name_file_and_line(
    synthetic_set_copy, tmp_path, capsys, kind
):
    _release(synthetic_set_copy.root)
    path = _file(synthetic_set_copy, kind, 'val')
    with open(path, 'rb') as f:
        content = f.read()
    with open(path, 'wb') as f:
        f.write(content + b'caf\xe9\n')
    lineno = len(content.splitlines()) + 1
    code, _, err = _run(capsys, synthetic_set_copy.root, tmp_path / 'o')
    assert f'{path}:{lineno}: not UTF-8 text (byte 0xe9 at column 4)' in _one_error_line(code, err)


def test_non_utf8_test_prompt_file(synthetic_set_copy, tmp_path, capsys):
    _release(synthetic_set_copy.root)
    path = _file(synthetic_set_copy, 'prompt', 'test')
    with open(path, 'wb') as f:
        f.write(b'\xff the car\n')
    code, _, err = _run(capsys, synthetic_set_copy.root, tmp_path / 'o')
    assert f'{path}:1: not UTF-8 text (byte 0xff at column 1)' in _one_error_line(code, err)


def test_non_utf8_manifest_names_file_and_line(synthetic_set_copy, tmp_path, capsys):
    manifest = osp.join(synthetic_set_copy.root, 'prompts.jsonl')
    lines = open(manifest, 'rb').read().splitlines()
    lines[4] = lines[4].replace(b'the', b'th\xe8', 1)
    with open(manifest, 'wb') as f:
        f.write(b'\n'.join(lines) + b'\n')
    code, _, err = _run(capsys, synthetic_set_copy.root, tmp_path / 'o')
    assert f'{manifest}:5: not UTF-8 text (byte 0xe8' in _one_error_line(code, err)


def test_prompt_file_byte_order_marks_are_stripped_and_nul_refused(
    synthetic_set_copy, tmp_path, capsys
):
    import mmengine

    _release(synthetic_set_copy.root)
    path = _file(synthetic_set_copy, 'prompt', 'val')
    fid = synthetic_set_copy.split_ids('val')[0]
    with open(path, 'wb') as f:
        f.write('\ufeffthe car\ufeff on the left\n'.encode())
    code, _, err = _run(capsys, synthetic_set_copy.root, tmp_path)
    assert code == 0, err
    val = mmengine.load(tmp_path / 'talk2radar_infos_val.pkl')['data_list']
    assert next(d for d in val if d['frame_id'] == fid)['prompt'] == 'the car on the left'
    with open(path, 'wb') as f:
        f.write(b'the car\nthe \x00 cyclist\n')
    code, _, err = _run(capsys, synthetic_set_copy.root, tmp_path)
    assert f'{path}:2: NUL character in the prompt (column 5)' in _one_error_line(code, err)


@pytest.mark.parametrize(
    'prompt, problem',
    [
        ('the car\u0000', 'NUL character in the prompt (column 8)'),
        ('the \ud800 car', 'the prompt is not valid Unicode (lone surrogate at column 5)'),
    ],
)
def test_manifest_prompts_refused(tmp_path, prompt, problem):
    manifest = tmp_path / 'm.jsonl'
    manifest.write_text(json.dumps(dict(frame='00001', prompt=prompt, objects=[])) + '\n')
    with pytest.raises(InvalidInputError) as err:
        read_manifest(str(manifest))
    assert str(err.value) == f'{manifest}:1: {problem}'


def test_manifest_prompt_byte_order_mark_is_stripped(tmp_path):
    manifest = tmp_path / 'm.jsonl'
    manifest.write_text(json.dumps(dict(frame='00001', prompt='\ufeffthe  car', objects=[])) + '\n')
    assert read_manifest(str(manifest))['00001'][0].prompt == 'the car'


# ------------------------------------------------------------------ operating-system errors


def _unwritable_folder(tmp_path):
    """A folder no file can be created in: read-only for a normal user; as root (whom file
    modes do not stop) sysfs, which refuses new files."""
    if os.geteuid() != 0:
        folder = tmp_path / 'read_only'
        folder.mkdir()
        folder.chmod(0o500)
        return folder
    return '/sys'


def test_os_errors_are_one_line_naming_the_path(synthetic_set, tmp_path, capsys):
    a_file = tmp_path / 'a_file'
    a_file.write_text('x')
    cases = [
        (synthetic_set.root, a_file, f'{a_file}: output folder is an existing file'),
        (synthetic_set.root, a_file / 'out', f'{a_file / "out"}: cannot write the output folder'),
        (a_file, tmp_path / 'o', f'{a_file}: not a folder'),
    ]
    folder = _unwritable_folder(tmp_path)
    cases.append((synthetic_set.root, folder, f'{folder}: cannot write the output folder'))
    for root, out, message in cases:
        code, _, err = _run(capsys, root, out)
        assert message in _one_error_line(code, err), (root, out)
    # a split file that is a folder
    split_dir = tmp_path / 'root' / SENSOR / 'ImageSets' / 'train.txt'
    split_dir.mkdir(parents=True)
    (tmp_path / 'root' / SENSOR / 'training').mkdir()
    code, _, err = _run(capsys, tmp_path / 'root', tmp_path / 'o2')
    assert f'{split_dir}: split file is not a file' in _one_error_line(code, err)


def test_synth_os_errors_are_one_line(tmp_path, capsys):
    a_file = tmp_path / 'a_file'
    a_file.write_text('x')
    for out in (a_file, a_file / 'data'):
        code = main(['synth', '--out', str(out), '--frames', '2'])
        err = capsys.readouterr().err
        assert code == 2 and len(err.strip().splitlines()) == 1 and str(a_file) in err, err
