"""Info files cannot corrupt memory or take the machine's memory (issue 24, item 1).

The forged files are written opcode by opcode (what a hostile file holds, not what numpy's
pickler writes). Crash tests run the reader in a subprocess so that a regression kills that
process, not pytest.
"""

import json
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io import safe_load
from t2r_plugin.io.safe_load import info_file_bytes, load_info_file, safe_unpickle
from tests import REPO

from .forged_pickles import (
    bytearray_of,
    fanned_references,
    global_op,
    nested_lists,
    object_array_from_bytes,
    text_op,
)

READ = (
    'import sys; from t2r_plugin.io.safe_load import load_info_file\n'
    'try:\n'
    '    d = load_info_file(sys.argv[1]); print(repr(d)[:200])\n'
    'except ValueError as e:\n'
    '    print(e); sys.exit(2)\n'
)


def _run(code: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, '-c', code, *args], capture_output=True, text=True, env=env, timeout=120
    )


def test_forged_object_array_crashes_plain_pickle_and_is_refused(tmp_path):
    path = tmp_path / 'forged_infos.pkl'
    path.write_bytes(object_array_from_bytes())
    assert len(path.read_bytes()) < 200
    # the primitive is real: plain pickle builds an object array whose item is 0x4141...
    plain = _run(
        'import pickle, sys; a = pickle.load(open(sys.argv[1], "rb"))["data_list"][0]; '
        'print(repr(a))',
        str(path),
    )
    assert plain.returncode < 0, (plain.returncode, plain.stdout, plain.stderr)
    ours = _run(READ, str(path))
    assert ours.returncode == 2, (ours.returncode, ours.stderr)
    line = ours.stdout.strip()
    assert '\n' not in line and 'forged_infos.pkl: refused to load' in line
    assert "numpy dtype 'O8'" in line


@pytest.mark.parametrize(
    'state',
    [
        (3, '|', None, None, None, -1, -1, 0),  # object dtype, flags cleared
        (3, '<', None, None, None, 64, 8, 0),  # float64 told it is 64 bytes wide
        (3, '<', ('a',), {'a': 1}, None, -1, -1, 0),  # fields
    ],
)
def test_dtype_build_state_other_than_numpys_own_is_refused(state):
    spec = 'O8' if state[1] == '|' else 'f8'
    data = (
        pickle.PROTO
        + b'\x02'
        + global_op('numpy', 'dtype')
        + text_op(spec)
        + pickle.NEWFALSE
        + pickle.NEWTRUE
        + pickle.TUPLE3
        + pickle.REDUCE
        + pickle.dumps(state, protocol=2)[2:-1]
        + pickle.BUILD
        + pickle.STOP
    )
    with pytest.raises(InvalidInputError, match=r'd\.pkl: refused to load: .*numpy dtype'):
        safe_unpickle(data, 'd.pkl')


def test_build_on_a_rebuilt_array_or_an_allowed_global_is_refused():
    arr = pickle.dumps(np.arange(3.0), protocol=2)[:-1]  # an array; then BUILD on it again
    again = arr + pickle.dumps((1, (1,), np.dtype('f8'), False, b'\0' * 8), protocol=2)[2:-1]
    with pytest.raises(InvalidInputError, match='state numpy never writes'):
        safe_unpickle(again + pickle.BUILD + pickle.STOP, 'a.pkl')
    on_global = (
        pickle.PROTO
        + b'\x02'
        + global_op('builtins', 'list')
        + pickle.EMPTY_DICT
        + pickle.BUILD
        + pickle.STOP
    )
    with pytest.raises(InvalidInputError, match='BUILD on builtins.list'):
        safe_unpickle(on_global, 'g.pkl')


@pytest.mark.parametrize(
    'data, needle',
    [
        (bytearray_of(6 * 2**30), r'bytearray\(6442450944\)'),
        (bytearray_of(2**62), r'bytearray\('),
        (fanned_references(8), 'referents when read'),
        (fanned_references(5), 'referents when read'),
        (nested_lists(100), 'nested deeper than 32'),
        (nested_lists(100_000), 'nested deeper than 32'),
    ],
    ids=['bytearray 6G', 'bytearray 2**62', 'refs 2**40', 'refs 2**25', 'depth 100', 'depth 1e5'],
)
def test_sizes_are_bounded_while_loading(tmp_path, data, needle):
    path = tmp_path / 'huge_infos.pkl'
    path.write_bytes(data)
    ours = _run(READ, str(path))  # a regression would allocate or recurse: not in pytest
    assert ours.returncode == 2, (ours.returncode, ours.stdout, ours.stderr[-500:])
    assert 'huge_infos.pkl: refused to load' in ours.stdout
    assert __import__('re').search(needle, ours.stdout), ours.stdout


def test_deep_json_infos_are_one_line(tmp_path):
    for depth in (40, 200_000):
        path = tmp_path / 'deep.json'
        path.write_text('[' * depth + ']' * depth)
        with pytest.raises(
            InvalidInputError, match=r'deep\.json: refused to load: .*nested deeper than 32'
        ):
            load_info_file(path)
    path.write_text(json.dumps({'data_list': [[[1]]]}))
    assert load_info_file(path) == {'data_list': [[[1]]]}


def test_object_arrays_are_refused_even_when_numpy_writes_them():
    for protocol in (2, 4, 5):
        data = pickle.dumps({'a': np.array([1, None], dtype=object)}, protocol=protocol)
        with pytest.raises(InvalidInputError, match="numpy dtype 'O8'"):
            safe_unpickle(data, 'o.pkl')


def test_the_converters_writer_round_trips(tmp_path):
    obj = dict(
        metainfo=dict(dataset='Talk2Radar', classes=['Car'], data_root=str(tmp_path)),
        data_list=[dict(sample_idx=i, prompt='the car', bbox=[1.0, 2.5]) for i in range(3)],
    )
    for name in ('i.pkl', 'i.json'):
        path = tmp_path / name
        path.write_bytes(info_file_bytes(obj, path))
        assert load_info_file(path) == obj


def test_limits_hold_shared_references_of_a_real_size():
    """Shared references within the limit load (and keep their sharing cheap)."""
    leaf = list(range(10))
    data = pickle.dumps({'data_list': [leaf] * 1000}, protocol=2)
    assert safe_unpickle(data, 'ok.pkl')['data_list'][999] == leaf
    assert safe_load.MAX_REFERENTS >= 10 * 2**20


def test_a_text_model_whose_weights_would_run_code_is_one_line_naming_the_file(tmp_path):
    """A Hugging Face folder whose ``pytorch_model.bin`` pickles ``os.system`` (no safetensors)."""
    import shutil

    import torch

    from t2r_plugin.models.text_encoders import load_text_model, resolve_text_model

    folder = tmp_path / 'model'
    shutil.copytree(resolve_text_model(None), folder)
    for path in folder.glob('*.safetensors'):
        path.unlink()
    marker = tmp_path / 'marker'

    class _Evil:
        def __reduce__(self):
            return os.system, (f'touch {marker}',)

    torch.save({'x': _Evil()}, folder / 'pytorch_model.bin')
    with pytest.raises(ValueError) as err:
        load_text_model(str(folder))
    text = str(err.value)
    assert text.startswith(f'{folder / "pytorch_model.bin"}: refused to load')
    assert 'system' in text and 'weights_only=False' not in text and '\n' not in text
    assert not marker.exists()


def test_plain_bin_weights_load_or_are_one_line_saying_why(tmp_path):
    """Plain ``pytorch_model.bin`` weights: transformers 5 / torch 2.13 loads them; transformers
    4.50+ refuses every ``.bin`` under torch < 2.6 (openmmlab-2.1), which is one line."""
    import shutil

    import torch
    from packaging.version import Version

    from t2r_plugin.models.text_encoders import load_text_model, resolve_text_model

    folder = tmp_path / 'model'
    shutil.copytree(resolve_text_model(None), folder)
    want = load_text_model(str(folder)).state_dict()
    for path in folder.glob('*.safetensors'):
        path.unlink()
    torch.save(want, folder / 'pytorch_model.bin')
    try:
        model = load_text_model(str(folder))
    except ValueError as err:
        text = str(err)
        assert Version(torch.__version__.split('+')[0]) < Version('2.6'), text
        assert text.startswith(f'{folder / "pytorch_model.bin"}: refused to load')
        assert 'torch >= 2.6' in text and 'global' not in text and '\n' not in text
    else:
        got = model.state_dict()
        assert set(got) == set(want) and all(torch.equal(got[k], want[k]) for k in want)
