"""Import a script of benchmarks/ as a module (it imports its sibling ``common``)."""

import importlib.util
import sys

from tests import REPO

BENCHMARKS = REPO / 'benchmarks'


def load_benchmark(name: str):
    """``benchmarks/<name>.py`` as a module."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f'{name}.py')
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARKS))
    return module
