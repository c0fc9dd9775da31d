"""Run ``t2r`` commands in a fresh interpreter and list the heavy packages they imported."""

import json
import subprocess
import sys

from tests import REPO

#: Packages that cost seconds to import; none of them may be loaded by a light command.
HEAVY = ('torch', 'mmcv', 'mmengine', 'mmdet', 'mmdet3d', 'transformers', 'numba', 'spconv')

RUN_CLI = f"""
import json, sys
from t2r_plugin.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exit_:
    code = exit_.code
print(json.dumps(dict(code=code, heavy=sorted(m for m in {HEAVY!r} if m in sys.modules))),
      file=sys.stderr)
"""


def run_light(*args: str) -> dict:
    """Run ``t2r ARGS`` in a fresh process; returns its exit code and the heavy modules."""
    proc = subprocess.run(
        [sys.executable, '-c', RUN_CLI, *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    report = json.loads(proc.stderr.strip().splitlines()[-1])
    report['stdout'] = proc.stdout
    return report
