"""pyproject.toml declares what the plugin imports, with ranges the test environment is in."""

import importlib.metadata
from pathlib import Path

from packaging.requirements import Requirement

try:
    import tomllib
except ImportError:  # Python 3.10 (the openmmlab-2.1 stack): pytest's own TOML reader
    import tomli as tomllib

from t2r_plugin.compat import REQUIRED_STACK

PYPROJECT = Path(__file__).resolve().parents[2] / 'pyproject.toml'


def declared(group=None):
    project = tomllib.loads(PYPROJECT.read_text())['project']
    names = project['dependencies'] if group is None else project['optional-dependencies'][group]
    return [Requirement(r) for r in names]


def test_declared_ranges_hold_the_tested_versions():
    for req in declared() + declared('test'):
        version = importlib.metadata.version(req.name)
        assert req.specifier.contains(version, prereleases=True), f'{req}: installed {version}'


def test_every_third_party_import_of_the_package_is_declared_or_left_to_the_setup():
    """The light imports are declared; the heavy stack is the setup script's (checked by
    compat at registration); the optional ones are named here."""
    names = {r.name.lower().replace('_', '-') for r in declared()}
    heavy = {dist for dist, _ in REQUIRED_STACK.values()} - {'mmengine'}  # mmengine is light
    assert not names & heavy  # torch, mmcv (compiled), mmdet, mmdet3d stay with the setup
    for dist in ('numpy', 'mmengine', 'transformers', 'matplotlib', 'pillow', 'plotly'):
        assert dist in names, dist
