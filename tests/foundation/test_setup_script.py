"""scripts/setup.sh's stack selection, checked without installing anything.

The script is run for real; every case stops before pip runs (an unknown stack or option, the
wrong Python, ``--print``, ``--check``), so these tests take well under a second each.
"""

import os
import subprocess
import sys

import pytest

from tests import REPO

SETUP = REPO / 'scripts' / 'setup.sh'


def run_setup(*args, **env):
    full_env = {k: v for k, v in os.environ.items() if not k.startswith('T2R_')}
    full_env.pop('PYTHON', None)
    full_env.update(env)
    return subprocess.run(
        ['bash', str(SETUP), *args], capture_output=True, text=True, env=full_env, timeout=60
    )


def settings(**env):
    proc = run_setup('--print', **env)
    assert proc.returncode == 0, proc.stderr
    return dict(line.split('=', 1) for line in proc.stdout.splitlines())


def test_unknown_stack_is_one_line_error_before_anything_is_made(tmp_path):
    venv = tmp_path / 'venv'
    proc = run_setup(T2R_STACK='openmmlab-9', T2R_VENV=str(venv), T2R_CACHE=str(tmp_path))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "setup: unknown T2R_STACK 'openmmlab-9' (known: default, openmmlab-2.1)"
    ]
    assert proc.stdout == '' and not venv.exists() and list(tmp_path.iterdir()) == []


def test_unknown_option_is_an_error():
    proc = run_setup('--dry-run')
    assert proc.returncode == 2 and "unknown option '--dry-run'" in proc.stderr


def test_each_stack_has_its_own_venv_python_requirements_and_wheel_folder(tmp_path):
    default = settings(T2R_CACHE=str(tmp_path))
    old = settings(T2R_STACK='openmmlab-2.1', T2R_CACHE=str(tmp_path))
    assert default['venv'] == str(REPO / '.venv') and default['python'] == 'python3.11'
    assert default['requirements'] == str(REPO / 'requirements')
    assert default['wheels'] == str(tmp_path / 'wheels')  # where the cached wheel always was
    assert old['venv'] == str(REPO / '.venv-openmmlab-2.1') and old['python'] == 'python3.10'
    assert old['requirements'] == str(REPO / 'requirements' / 'openmmlab-2.1')
    assert old['wheels'] == str(tmp_path / 'wheels' / 'openmmlab-2.1')
    for name in ('torch.txt', 'build.txt', 'stack.txt'):
        assert (REPO / 'requirements' / 'openmmlab-2.1' / name).is_file()
    assert os.path.dirname(old['stamp']) == old['venv'] and default['stamp'] != old['stamp']
    over = settings(T2R_STACK='openmmlab-2.1', T2R_VENV=str(tmp_path / 'v'), PYTHON='/x/py')
    assert over['venv'] == str(tmp_path / 'v') and over['python'] == '/x/py'


def test_check_says_whether_the_stack_is_current(tmp_path):
    venv = tmp_path / 'venv'
    env = dict(T2R_STACK='openmmlab-2.1', T2R_VENV=str(venv))
    proc = run_setup('--check', **env)
    assert proc.returncode == 1 and 'is not set up' in proc.stdout
    (venv / 'bin').mkdir(parents=True)
    (venv / 'bin' / 'python').symlink_to(sys.executable)
    (venv / '.t2r-setup-openmmlab-2.1-0000000000000000').touch()  # an older setup's stamp
    proc = run_setup('--check', **env)
    assert proc.returncode == 1 and 'is out of date' in proc.stdout
    stamp = settings(**env)['stamp']
    open(stamp, 'w').close()
    proc = run_setup('--check', **env)
    assert proc.returncode == 0 and 'is set up and current' in proc.stdout


def test_wrong_python_version_is_refused_before_the_venv_is_made(tmp_path):
    stack, wrong = (
        ('default', '3.11') if sys.version_info[:2] == (3, 10) else ('openmmlab-2.1', '3.10')
    )
    venv = tmp_path / 'venv'
    proc = run_setup(T2R_STACK=stack, T2R_VENV=str(venv), PYTHON=sys.executable)
    assert proc.returncode == 2 and not venv.exists()
    assert f'the {stack} stack needs {wrong}' in proc.stderr


@pytest.mark.parametrize(
    'args, stack, venv',
    [
        ((), 'default', '.venv'),
        (('STACK=openmmlab-2.1',), 'openmmlab-2.1', '.venv-openmmlab-2.1'),
        (('VENV=.venv-openmmlab-2.1',), 'openmmlab-2.1', '.venv-openmmlab-2.1'),
    ],
)
def test_make_hands_the_stack_to_the_setup_script(args, stack, venv):
    # not the variables of a `make test-fast STACK=...` this test may run under
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ('MAKEFLAGS', 'MFLAGS', 'MAKELEVEL', 'STACK', 'VENV', 'T2R_STACK', 'T2R_VENV')
    }
    proc = subprocess.run(
        ['make', '-n', '--no-print-directory', '-C', str(REPO), 'test-fast', *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    setup_line, pytest_line = proc.stdout.splitlines()[:2]
    assert setup_line.startswith(f'T2R_STACK={stack} T2R_VENV={REPO / venv} bash scripts/setup.sh')
    assert pytest_line.startswith(f'{venv}/bin/python -m pytest tests -m "not slow"')
