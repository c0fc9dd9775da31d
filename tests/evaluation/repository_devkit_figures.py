"""Write the figures the VoD devkit's *repository* version computes on the test fixtures.

The PyPI package ``vod-tudelft`` 1.0.3 (installed in the test run) still has the +0.01 yaw and
image-box offsets that the devkit's repository removed (commit ae5a21e, "remove debugging
changes to the eval script. fixes issue #26"), so ``devkit='repository'`` cannot be checked
against the installed devkit. This script runs the repository's devkit itself (a checkout of
github.com/tudelft-iv/view-of-delft-dataset given on the command line, imported as ``vod``;
nothing of it is copied) on the fixtures of :data:`CASES` and writes every figure to
``tests/evaluation/data/vod_devkit_repository.json``, which
``test_vod_eval_repository_devkit.py`` compares with ``devkit='repository'``:

    git clone https://github.com/tudelft-iv/view-of-delft-dataset /tmp/vod-devkit
    PYTHONPATH=/tmp/vod-devkit:$PWD .venv/bin/python \\
        tests/evaluation/repository_devkit_figures.py /tmp/vod-devkit
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

#: name -> arguments of ``t2r_plugin.testing.random_label_frames``.
CASES = {
    'seed0_60frames': dict(seed=0, num_frames=60),
    'seed3_60frames_crowded': dict(
        seed=3, num_frames=60, wrong_class=0.5, small=0.5, duplicate=0.8
    ),
}
OUT = Path(__file__).resolve().parent / 'data' / 'vod_devkit_repository.json'


def main(devkit_root: str) -> int:
    import vod.evaluation

    from t2r_plugin.testing import random_label_frames, run_vod_devkit, write_label_folders

    root = Path(devkit_root).resolve()
    used = Path(vod.evaluation.__file__).resolve()
    if root not in used.parents:
        raise SystemExit(
            f'vod is imported from {used}, not from {root}: put it first on PYTHONPATH'
        )
    commit = subprocess.run(
        ['git', '-C', str(root), 'rev-parse', 'HEAD'], capture_output=True, text=True
    ).stdout.strip()
    figures = {}
    for name, kwargs in CASES.items():
        with tempfile.TemporaryDirectory() as tmp:
            gt_dir, pred_dir = write_label_folders(tmp, random_label_frames(**kwargs))
            figures[name] = run_vod_devkit(gt_dir, pred_dir)
    OUT.write_text(
        json.dumps(
            dict(
                devkit='github.com/tudelft-iv/view-of-delft-dataset',
                commit=commit or 'unknown',
                command='PYTHONPATH=<devkit checkout>:<t2r-plugin checkout> python '
                'tests/evaluation/repository_devkit_figures.py <devkit checkout>',
                cases=CASES,
                figures=figures,
            ),
            indent=1,
            sort_keys=True,
        )
        + '\n'
    )
    print(f'wrote {OUT}')
    return 0


if __name__ == '__main__':
    sys.exit(main(*sys.argv[1:]))
