"""Tracebacks and unclear messages: every failure here is one line on stderr, exit 2 (or, for
the API, one clear exception), naming the file and the problem."""

import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from t2r_plugin.apis import Talk2RadarInferencer
from t2r_plugin.cli import main
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import read_calib

CAR = 'Car 0.00 0 -1.57 100.0 200.0 300.0 400.0 1.50 1.80 4.00 1.0 1.6 12.0 -1.57'
UNWRITABLE = Path('/sys/t2r-cannot-write-here')  # refused even to root


def _refuses_files(folder: Path) -> bool:
    try:
        tempfile.NamedTemporaryFile(dir=folder).close()
    except OSError:
        return folder.is_dir()
    return False


def one_line(capsys, *needles) -> str:
    """The captured stderr: a single ``t2r <command>: error:`` line holding every needle."""
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if ': error: ' in line]
    assert len(errors) == 1 and 'Traceback' not in err, err
    for needle in needles:
        assert str(needle) in errors[0], (needle, errors[0])
    return errors[0]


@pytest.fixture()
def label_folders(tmp_path):
    gt, pred = tmp_path / 'gt', tmp_path / 'pred'
    for folder in (gt, pred):
        folder.mkdir()
        (folder / '00001.txt').write_text(CAR + (' 0.9' if folder == pred else '') + '\n')
    return str(gt), str(pred)


def test_os_errors_are_one_line_naming_the_path(tmp_path, label_folders, capsys):
    gt, pred = label_folders
    a_file = tmp_path / 'a_file'
    a_file.write_text('x')
    cases = [
        (['synth', '--out', str(a_file / 'x'), '--frames', '2'], a_file),  # NotADirectory
        (['synth', '--out', str(a_file), '--frames', '2'], a_file),  # a file, not a folder
        (['eval', '--gt-labels', gt, '--pred-labels', pred, '--json', str(tmp_path)], tmp_path),
        (
            ['create-data', '--root', str(tmp_path / 'absent'), '--out', str(tmp_path / 'o')],
            'absent',
        ),
    ]
    if _refuses_files(UNWRITABLE.parent):
        cases += [
            (['synth', '--out', str(UNWRITABLE), '--frames', '2'], UNWRITABLE),  # EPERM
            (
                ['eval', '--gt-labels', gt, '--pred-labels', pred, '--json', str(UNWRITABLE)],
                UNWRITABLE,
            ),
        ]
    for args, path in cases:
        assert main(args) == 2, args
        one_line(capsys, path)


def test_out_of_range_cloud_gives_empty_results_and_a_warning(demo_config, checkpoints, tmp_path):
    inferencer = Talk2RadarInferencer(demo_config, checkpoints['full'])
    behind = np.zeros((50, 7), np.float32)
    behind[:, 0] = -20.0  # behind the radar: outside the point range
    with pytest.warns(UserWarning, match="none of its 50 points lies in the model's point range"):
        results = inferencer(behind, ['the car', 'the cyclist'])
    assert [r['bboxes_3d'] for r in results] == [[], []]
    path = tmp_path / 'behind.bin'
    behind.tofile(path)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        rc = main(
            ['infer', demo_config, checkpoints['full'], '--points', str(path), '--prompt', 'a car']
        )
    assert rc == 0


def test_prompt_device_and_checkpoint_problems_are_one_line(
    demo_config, checkpoints, radar_frame, capsys
):
    base = ['infer', demo_config, checkpoints['full'], '--points', radar_frame['points']]
    assert main(base + ['--prompt', 'caf\udce9 car']) == 2  # bytes that were not UTF-8
    one_line(capsys, 'not valid UTF-8', '0xe9')
    assert main(base + ['--prompt', 'the\x00car']) == 2
    one_line(capsys, 'U+0000')
    absent = 'cuda:0' if not torch.cuda.is_available() else f'cuda:{torch.cuda.device_count()}'
    for device in (absent, 'gpu7', 'cpu:x'):
        assert main(base + ['--prompt', 'the car', '--device', device]) == 2
        one_line(capsys, repr(device))
    for name in ('random', 'truncated', 'empty_file', 'raw_pickle', 'refused'):
        args = ['infer', demo_config, checkpoints[name], '--points', radar_frame['points']]
        assert main(args + ['--prompt', 'the car']) == 2
        line = one_line(capsys, checkpoints[name])
        assert 'weights_only=False' not in line and 'Re-running' not in line
    assert not os.path.exists(checkpoints['marker'])


def test_bad_configs_are_one_line_naming_the_file(checkpoints, radar_frame, tmp_path, capsys):
    unknown = tmp_path / 'unknown_type.py'
    unknown.write_text("model = dict(type='NoSuchDetector')\n")
    syntax = tmp_path / 'syntax.py'
    syntax.write_text('model = dict(type=\n')
    raising = tmp_path / 'raising.py'
    raising.write_text("raise RuntimeError('boom')\n")
    no_pipeline = tmp_path / 'no_pipeline.py'
    no_pipeline.write_text(
        "_base_ = ['"
        + str(Path(__file__).parents[2] / 'configs' / 'demo')
        + '/'
        + 't-radarnet_pillar032_second_dfpn_ggf_minilm_1xb4-cosine-400iter_talk2radar-radar5.py'
        + "']\ntest_dataloader = None\n"
    )
    for config, problem in (
        (checkpoints['full'], 'not a config file'),
        (str(unknown), 'cannot build its model'),
        (str(syntax), 'syntax error'),
        (str(raising), 'boom'),
        (str(no_pipeline), 'test_dataloader'),
        (str(tmp_path / 'absent.py'), 'config file not found'),
    ):
        args = ['infer', config, checkpoints['full'], '--points', radar_frame['points']]
        assert main(args + ['--prompt', 'the car']) == 2, config
        one_line(capsys, config, problem)


def test_calibration_dict_missing_a_key_names_the_key(demo_config, radar_frame):
    inferencer = Talk2RadarInferencer(demo_config)
    calib = read_calib(radar_frame['calib'])
    for key in ('P2', 'R0_rect', 'Tr_velo_to_cam'):
        partial = {k: v for k, v in calib.items() if k != key}
        with pytest.raises(ValueError, match=f"lacks the key '{key}'"):
            inferencer(radar_frame['points'], 'the car', calib=partial)
    with pytest.raises(ValueError, match="'Tr_velo_to_cam' is singular"):
        inferencer(
            radar_frame['points'], 'the car', calib={**calib, 'Tr_velo_to_cam': np.zeros((3, 4))}
        )
    with pytest.raises(ValueError, match="'P2' has shape"):
        inferencer(radar_frame['points'], 'the car', calib={**calib, 'P2': np.ones(5)})


def test_non_utf8_prediction_file_names_file_and_line(label_folders, capsys):
    gt, pred = label_folders
    bad = Path(pred) / '00001.txt'
    bad.write_bytes((CAR + ' 0.9\n').encode() + b'Caf\xe9 0.0 0 0 1 2 3 4 1 1 1 1 1 1 0 0.5\n')
    assert main(['eval', '--gt-labels', gt, '--pred-labels', pred]) == 2
    one_line(capsys, f'{bad}:2: not UTF-8 text (byte 0xe9')


def test_data_errors_reach_the_api_as_one_clear_exception(synthetic_set, tmp_path):
    from t2r_plugin.io.safe_load import load_info_file

    for data, problem in (
        (b'', 'not a readable info pickle'),
        (b'\x80\x02}q\x00.'[:3], 'not a readable info pickle'),
        (os.urandom(64), 'not a readable info pickle|refused to load'),
    ):
        path = tmp_path / 'broken.pkl'
        path.write_bytes(data)
        with pytest.raises(InvalidInputError, match=problem):
            load_info_file(path)
    with pytest.raises(InvalidInputError, match=r'infos\.yaml: info files are \.pkl or \.json'):
        load_info_file(tmp_path / 'infos.yaml')
    (tmp_path / 'bad.json').write_bytes(b'{"metainfo": \xff}')
    with pytest.raises(InvalidInputError, match='bad.json: not UTF-8'):
        load_info_file(tmp_path / 'bad.json')
