"""Talk2Car command files: the release's format is read; every malformed field is named.

The files are written as the Talk2Car release writes them (rotation numbers as strings, the
``2d_box`` and ``t2c_img`` keys, test commands without a referred object).
"""

import json

import pytest

from t2r_plugin.datasets.talk2car_converter import load_talk2car_commands
from t2r_plugin.errors import InvalidInputError

#: The first command of the release's val file, as published.
RELEASE_COMMAND = {
    'scene_token': '40516b7f46e548d19dfee580e9a5afa6',
    'sample_token': '2d4d3768518744a8b785c3fc16d1bff3',
    'translation': [-12.975481818041906, 1.3599924571610564, 34.61245070410038],
    'size': [1.906, 4.742, 2.0],
    'rotation': [
        '-0.13194524184049405',
        '-0.1456783074380577',
        '-0.6872109318289954',
        '0.6993635814598584',
    ],
    'command': 'once the light turns green, turn left behind the silver car',
    'obj_name': 'vehicle.car',
    'box_token': '528d43a3efda4f5c9df49bc11cd7e4ba',
    'command_token': '7292088026deffb23fefabfdbdf845e7',
    '2d_box': [260, 479, 191, 82],
    't2c_img': 'img_val_0.jpg',
}
TEST_KEYS = ('scene_token', 'sample_token', 'command', 'command_token', 't2c_img')


def write(tmp_path, commands, name='val_commands.json', **extra):
    path = tmp_path / name
    path.write_text(json.dumps(dict(commands=commands, scene_tokens=['s'], **extra)))
    return str(path)


def test_release_command_is_read_with_its_referent(tmp_path):
    (cmd,) = load_talk2car_commands(write(tmp_path, [RELEASE_COMMAND]))
    assert cmd.index == 0 and cmd.command == RELEASE_COMMAND['command']
    assert cmd.command_token == RELEASE_COMMAND['command_token']
    assert cmd.sample_token == RELEASE_COMMAND['sample_token']
    assert cmd.has_referent and cmd.box_token == RELEASE_COMMAND['box_token']
    assert cmd.obj_name == 'vehicle.car'
    assert cmd.translation == tuple(RELEASE_COMMAND['translation'])
    assert cmd.size == (1.906, 4.742, 2.0)
    assert cmd.rotation == pytest.approx([float(v) for v in RELEASE_COMMAND['rotation']], abs=1e-6)
    assert cmd.box_2d == (260.0, 479.0, 191.0, 82.0) and cmd.image_name == 'img_val_0.jpg'


def test_test_commands_have_no_referent(tmp_path):
    test = {k: RELEASE_COMMAND[k] for k in TEST_KEYS}
    (cmd,) = load_talk2car_commands(write(tmp_path, [test], 'test_commands.json'))
    assert not cmd.has_referent and cmd.translation is None and cmd.box_token is None


def test_synthetic_files_are_in_the_release_format(talk2car_set):
    counts = {}
    for split, path in talk2car_set.command_files.items():
        commands = load_talk2car_commands(path)
        assert all(c.has_referent == (split != 'test') for c in commands)
        counts[split] = len(commands)
    assert counts == {'train': 6, 'val': 6, 'test': 6}  # 3 key frames x 2 commands


def test_whitespace_of_the_command_is_collapsed(tmp_path):
    cmd = dict(RELEASE_COMMAND, command='  there is my friend in the white car.\n get close ')
    (parsed,) = load_talk2car_commands(write(tmp_path, [cmd]))
    assert parsed.command == 'there is my friend in the white car. get close'


@pytest.mark.parametrize(
    'change, message',
    [
        (dict(command=''), 'empty prompt'),
        (dict(command=None), '"command" must be a string'),
        (dict(command_token=''), '"command_token" must be a non-empty string'),
        (dict(translation=[1.0, 2.0]), '"translation" must be a list of 3 numbers'),
        (dict(translation=[1.0, 'x', 3.0]), '"translation" must hold 3 finite numbers'),
        (dict(translation=[1.0, float('nan'), 3.0]), '"translation" must hold 3 finite numbers'),
        (dict(size=[1.9, 0.0, 2.0]), '"size" must be positive'),
        (dict(rotation=['0.5', 'half', '0.5', '0.5']), '"rotation" must hold 4 finite numbers'),
        (dict(rotation=['1', '1', '0', '0']), 'not a unit quaternion'),
        (dict(box_token=7), '"box_token" must be a non-empty string'),
        (dict({'2d_box': [1, 2, -3, 4]}), 'negative width or height'),
    ],
)
def test_malformed_fields_name_the_file_and_the_command(tmp_path, change, message):
    good = dict(RELEASE_COMMAND, command_token='a' * 32)
    bad = dict(RELEASE_COMMAND, **change)
    path = write(tmp_path, [good, bad])
    with pytest.raises(ValueError, match=message) as err:
        load_talk2car_commands(path)
    assert isinstance(err.value, InvalidInputError)
    assert str(err.value).startswith(f'{path}: commands[1]: ')


def test_missing_keys_and_incomplete_referents_are_named(tmp_path):
    no_sample = {k: v for k, v in RELEASE_COMMAND.items() if k != 'sample_token'}
    with pytest.raises(ValueError, match=r'commands\[0\]: missing key\(s\) sample_token'):
        load_talk2car_commands(write(tmp_path, [no_sample]))
    no_size = {k: v for k, v in RELEASE_COMMAND.items() if k != 'size'}
    with pytest.raises(ValueError, match='incomplete: has .* but lacks size'):
        load_talk2car_commands(write(tmp_path, [no_size]))


def test_repeated_tokens_and_mixed_files_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r'commands\[1\]: command_token .* commands\[0\]'):
        load_talk2car_commands(write(tmp_path, [RELEASE_COMMAND, RELEASE_COMMAND]))
    test = {k: RELEASE_COMMAND[k] for k in TEST_KEYS}
    test['command_token'] = 'b' * 32
    with pytest.raises(ValueError, match=r'commands\[1\] lacks a referred object'):
        load_talk2car_commands(write(tmp_path, [RELEASE_COMMAND, test]))


def test_bad_files(tmp_path):
    with pytest.raises(ValueError, match='command file not found'):
        load_talk2car_commands(str(tmp_path / 'nope.json'))
    broken = tmp_path / 'broken.json'
    broken.write_text('{"commands": [')
    with pytest.raises(ValueError, match=r'broken.json: not valid JSON .* line 1'):
        load_talk2car_commands(str(broken))
    listing = tmp_path / 'list.json'
    listing.write_text('[]')
    with pytest.raises(ValueError, match='expected a JSON object with a "commands" list'):
        load_talk2car_commands(str(listing))
    latin = tmp_path / 'latin.json'
    latin.write_bytes('{"commands": ["caf\xe9"]}'.encode('latin-1'))
    with pytest.raises(ValueError, match='not UTF-8'):
        load_talk2car_commands(str(latin))
    with pytest.raises(ValueError, match=r'commands\[0\]: a command must be a JSON object'):
        load_talk2car_commands(write(tmp_path, ['turn left']))
