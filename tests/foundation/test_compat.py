"""The compatibility layer: stack check messages, spconv CPU backward, the CLI surface."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

import t2r_plugin
from t2r_plugin import compat
from t2r_plugin.cli import build_parser, main
from tests import REPO


def run_python(code: str, extra_path: Path, python: str = sys.executable):
    env = {'PYTHONPATH': f'{extra_path}:{REPO}', 'PATH': '/usr/bin:/bin', 'HOME': str(extra_path)}
    return subprocess.run([python, '-c', code], capture_output=True, text=True, env=env)


def test_mismatched_stack_is_one_clear_line(tmp_path):
    # A shadowing mmdet3d with the wrong version stands for a user's mismatched install.
    fake = tmp_path / 'mmdet3d'
    fake.mkdir()
    (fake / '__init__.py').write_text("__version__ = '1.0.0'\n")
    assert run_python('import t2r_plugin', tmp_path).returncode == 0  # the light package top
    proc = run_python('import t2r_plugin.registration', tmp_path)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert lines == [
        't2r-plugin: mmdet3d 1.0.0 is installed but 1.4.x is required; '
        'run `make setup` (README, first command) in the t2r-plugin checkout'
    ]


def test_missing_package_is_one_clear_line(tmp_path):
    fake = tmp_path / 'mmcv'
    fake.mkdir()
    (fake / '__init__.py').write_text("raise ImportError('libmmcv.so: cannot open')\n")
    proc = run_python('import t2r_plugin.registration', tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('t2r-plugin: mmcv is missing or broken')
    assert 'make setup' in lines[0]


def test_cli_reports_missing_stack_in_one_line(tmp_path):
    fake = tmp_path / 'mmdet'
    fake.mkdir()
    (fake / '__init__.py').write_text("__version__ = '2.0.0'\n")
    # commands without a model never import the stack ...
    proc = run_python('from t2r_plugin.cli import main; main(["--help"])', tmp_path)
    assert proc.returncode == 0 and 'create-data' in proc.stdout
    # ... those with one check it first
    proc = run_python(
        'import sys; from t2r_plugin.cli import main; sys.exit(main(['
        '"infer", "cfg.py", "ckpt.pth", "--points", "x.bin", "--prompt", "a car"]))',
        tmp_path,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        't2r infer: error: mmdet 2.0.0 is installed but 3.3.x is required; '
        'run `make setup` (README, first command) in the t2r-plugin checkout'
    ]


def test_installed_stack_passes_the_check():
    compat.check_stack()  # raises on this machine if setup went wrong


def test_spconv_backward_runs_on_cpu():
    spconv = pytest.importorskip('spconv.pytorch')
    assert compat.patch_spconv_cpu_stream()
    assert compat.patch_spconv_cpu_stream()  # idempotent
    from spconv.pytorch import ops

    if not torch.cuda.is_available():
        assert ops.get_current_stream() == 0
    conv = spconv.SubMConv3d(4, 8, 3, indice_key='s1')
    coords = torch.tensor(
        [[0, 1, 1, 1], [0, 1, 2, 1], [0, 2, 2, 2], [0, 3, 3, 3]], dtype=torch.int32
    )
    feats = torch.randn(4, 4, requires_grad=True)
    x = spconv.SparseConvTensor(feats, coords, spatial_shape=[5, 5, 5], batch_size=1)
    conv(x).features.sum().backward()
    assert feats.grad is not None and conv.weight.grad is not None
    assert float(conv.weight.grad.abs().sum()) > 0


def test_cli_version_and_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(['--version'])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f't2r-plugin {t2r_plugin.__version__}'
    help_text = build_parser().format_help()
    for command in ('synth', 'create-data', 'eval'):
        assert command in help_text


def test_console_script_is_installed():
    t2r = Path(sys.executable).with_name('t2r')
    proc = subprocess.run([str(t2r), '--help'], capture_output=True, text=True)
    assert proc.returncode == 0 and 'synth' in proc.stdout
