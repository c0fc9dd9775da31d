"""Speed of the VoD evaluation: t2r-plugin's ``evaluate_label_folders`` vs the official devkit.

Writes a Talk2Radar-sized validation set (1,296 frames by default) of synthetic KITTI label
folders: ground truth with 1-11 referred objects per frame (Car, Pedestrian, Cyclist, some Van,
Person_sitting and DontCare), and detector-like predictions (noisy true detections plus
low-scoring false positives, 16th score column). Both evaluators run on the same folders in this
process; the devkit (``vod.evaluation.Evaluation``) twice, because its first call includes numba
compilation. Then the whole processes, as a user runs them: ``t2r eval`` (subprocess, start-up
and file parsing included) against a subprocess running the devkit's ``Evaluation`` on the same
folders (its imports and numba compilation included). Prints both tables, checks that every
figure agrees (11-point figures from the devkit's result, 40-point ones from its ``do_eval``;
the whole-process runs compare their 11-point figures), writes
``benchmarks/results/metric_speed.json``. The devkit installed is the PyPI ``vod-tudelft``
1.0.3, so ours runs with ``devkit='pypi-1.0.3'`` (``t2r eval --devkit pypi-1.0.3``), the
variant that reproduces it.

    .venv/bin/python benchmarks/metric_speed.py [--frames 1296] [--seed 0]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from t2r_plugin.io.geometry import observation_angle
from t2r_plugin.io.kitti import KittiObject, format_label_line

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'results')
CLASSES = ('Car', 'Pedestrian', 'Cyclist')
DIMS = {
    'Car': (4.3, 1.6, 1.8),
    'Van': (5.0, 2.1, 1.9),
    'Pedestrian': (0.7, 1.7, 0.6),
    'Person_sitting': (0.8, 1.2, 0.6),
    'Cyclist': (1.8, 1.7, 0.6),
}
P2 = np.array([[1495.47, 0, 961.27], [0, 1495.47, 624.90], [0, 0, 1]])


def _image_box(loc, dims):
    """Image box of the box's bounding sphere projected with P2 (fast and plausible)."""
    x, y, z = loc
    length, height, width = dims
    r = 0.5 * np.hypot(length, width)
    u0, u1 = P2[0, 0] * (x - r) / z + P2[0, 2], P2[0, 0] * (x + r) / z + P2[0, 2]
    v0, v1 = P2[1, 1] * (y - height) / z + P2[1, 2], P2[1, 1] * y / z + P2[1, 2]
    return [max(u0, 0), max(v0, 0), min(u1, 1936), min(v1, 1216)]


def _line(name, occ, alpha, bbox, dims, loc, ry, score=None):
    """A label line written by t2r-plugin's KITTI writer; ``dims`` is (l, h, w)."""
    length, height, width = dims
    obj = KittiObject(
        name,
        0.0,
        int(occ),
        float(alpha),
        [float(v) for v in bbox],
        [float(height), float(width), float(length)],
        [float(v) for v in loc],
        float(ry),
        None if score is None else float(score),
    )
    return format_label_line(obj, with_score=score is not None)


def write_dataset(root: str, num_frames: int, seed: int):
    rng = np.random.default_rng(seed)
    gt_dir, pred_dir = os.path.join(root, 'gt'), os.path.join(root, 'pred')
    os.makedirs(gt_dir)
    os.makedirs(pred_dir)
    names = ['Car', 'Pedestrian', 'Cyclist', 'Van', 'Person_sitting']
    n_gt = n_dt = 0
    for f in range(num_frames):
        gt, dt = [], []
        for _ in range(int(rng.integers(1, 12))):
            name = str(rng.choice(names, p=[0.45, 0.25, 0.22, 0.05, 0.03]))
            dims = tuple(np.array(DIMS[name]) * rng.uniform(0.9, 1.1, 3))
            loc = (rng.uniform(-12, 12), rng.uniform(1.2, 2.0), rng.uniform(3, 50))
            ry = rng.uniform(-np.pi, np.pi)
            alpha = observation_angle(ry, loc[0], loc[2])
            bbox = _image_box(loc, dims)
            gt.append(_line(name, int(rng.integers(0, 3)), alpha, bbox, dims, loc, ry))
            if rng.random() < 0.7:
                name_d = {'Van': 'Car', 'Person_sitting': 'Pedestrian'}.get(name, name)
                loc_d = np.array(loc) + rng.normal(0, 0.3, 3) * [1, 0.2, 1]
                dims_d = np.array(dims) * rng.uniform(0.85, 1.15, 3)
                ry_d = ry + rng.normal(0, 0.2)
                dt.append(
                    _line(
                        name_d,
                        0,
                        observation_angle(ry_d, loc_d[0], loc_d[2]),
                        _image_box(loc_d, dims_d),
                        dims_d,
                        loc_d,
                        ry_d,
                        rng.uniform(0.3, 1.0),
                    )
                )
        if rng.random() < 0.1:
            gt.append(
                _line(
                    'DontCare',
                    -1,
                    -10,
                    [800, 500, 900, 600],
                    (-1, -1, -1),
                    (-1000, -1000, -1000),
                    -10,
                )
            )
        for _ in range(int(rng.integers(5, 25))):  # low-scoring false positives
            name = str(rng.choice(CLASSES))
            dims = tuple(np.array(DIMS[name]) * rng.uniform(0.9, 1.1, 3))
            loc = (rng.uniform(-12, 12), rng.uniform(1.2, 2.0), rng.uniform(3, 50))
            ry = rng.uniform(-np.pi, np.pi)
            dt.append(
                _line(
                    name,
                    0,
                    observation_angle(ry, loc[0], loc[2]),
                    _image_box(loc, dims),
                    dims,
                    loc,
                    ry,
                    rng.uniform(0.0, 0.5),
                )
            )
        rng.shuffle(dt)
        n_gt += len(gt)
        n_dt += len(dt)
        for folder, lines in ((gt_dir, gt), (pred_dir, dt)):
            with open(os.path.join(folder, f'{f:05d}.txt'), 'w') as fh:
                fh.write(''.join(line + '\n' for line in lines))
    return gt_dir, pred_dir, n_gt, n_dt


def run_devkit(gt_dir: str, pred_dir: str):
    """The official evaluation; returns (seconds, {our key: figure})."""
    from vod.evaluation import Evaluation
    from vod.evaluation import kitti_official_evaluate as official

    captured = []
    real = official.do_eval

    def recording(*args, **kwargs):
        out = real(*args, **kwargs)
        captured.append(out)
        return out

    official.do_eval = recording
    try:
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            res = Evaluation(test_annotation_file=gt_dir).evaluate(
                result_path=pred_dir, current_class=[0, 1, 2]
            )
        seconds = time.perf_counter() - start
    finally:
        official.do_eval = real
    figures = {}
    for area, dev_area, out in (('EAA', 'entire_area', captured[0]), ('DCA', 'roi', captured[1])):
        r40 = dict(zip(('3d', 'aos', 'bev'), (out[6], out[7], out[5])))
        for j, cls in enumerate(CLASSES):
            for m in ('3d', 'bev', 'aos'):
                figures[f'{area}/{cls}_{m}_R11'] = float(res[dev_area][f'{cls}_{m}_all'])
                figures[f'{area}/{cls}_{m}_R40'] = float(r40[m][j, 0, 1])
    return seconds, figures


def run_ours(gt_dir: str, pred_dir: str, devkit: str = None):
    from t2r_plugin.evaluation.functional.vod_eval import evaluate_label_folders

    start = time.perf_counter()
    res = evaluate_label_folders(gt_dir, pred_dir, devkit=devkit or DEVKIT)
    return time.perf_counter() - start, res


#: The variant of ours that reproduces the installed devkit (PyPI vod-tudelft 1.0.3).
DEVKIT = 'pypi-1.0.3'

#: The devkit's whole process: what a user runs on the two folders.
DEVKIT_PROCESS = """
import json, sys
from vod.evaluation import Evaluation
res = Evaluation(test_annotation_file=sys.argv[1]).evaluate(result_path=sys.argv[2],
                                                            current_class=[0, 1, 2])
print('FIGURES ' + json.dumps({area: {k: float(v) for k, v in figs.items()}
                               for area, figs in res.items()}))
"""


def _t2r_command() -> list:
    """The installed ``t2r`` console script (``python -m t2r_plugin.cli`` without one)."""
    script = Path(sys.executable).with_name('t2r')
    return [str(script)] if script.is_file() else [sys.executable, '-m', 't2r_plugin.cli']


def run_whole_processes(gt_dir: str, pred_dir: str, root: str):
    """Wall time of ``t2r eval`` and of the devkit's process; their 11-point figures."""
    out = os.path.join(root, 't2r_eval.json')
    start = time.perf_counter()
    proc = subprocess.run(
        _t2r_command()
        + ['eval', '--gt-labels', gt_dir, '--pred-labels', pred_dir, '--json', out]
        + ['--devkit', DEVKIT],
        capture_output=True,
        text=True,
    )
    ours_sec = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f't2r eval failed: {proc.stderr[-2000:]}')
    with open(out) as f:
        ours = json.load(f)
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, '-c', DEVKIT_PROCESS, gt_dir, pred_dir], capture_output=True, text=True
    )
    dev_sec = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f'devkit process failed: {proc.stderr[-2000:]}')
    res = json.loads(
        [line for line in proc.stdout.splitlines() if line.startswith('FIGURES ')][-1][
            len('FIGURES ') :
        ]
    )
    devkit = {
        f'{area}/{cls}_{m}_R11': res[dev_area][f'{cls}_{m}_all']
        for area, dev_area in (('EAA', 'entire_area'), ('DCA', 'roi'))
        for cls in CLASSES
        for m in ('3d', 'bev', 'aos')
    }
    return ours_sec, dev_sec, ours, devkit


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--frames', type=int, default=1296)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--out', default=os.path.join(RESULTS, 'metric_speed.json'))
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as root:
        gt_dir, pred_dir, n_gt, n_dt = write_dataset(root, args.frames, args.seed)
        ours_cold, ours = run_ours(gt_dir, pred_dir)
        ours_warm, _ = run_ours(gt_dir, pred_dir)
        dev_cold, devkit = run_devkit(gt_dir, pred_dir)
        dev_warm, devkit2 = run_devkit(gt_dir, pred_dir)
        proc_ours, proc_dev, proc_ours_figs, proc_dev_figs = run_whole_processes(
            gt_dir, pred_dir, root
        )
        # the devkit's repository version (no +0.01 offsets) on the same folders
        _, ours_repository = run_ours(gt_dir, pred_dir, devkit='repository')
    assert devkit == devkit2
    diffs = {k: abs(ours[k] - v) for k, v in devkit.items()}
    max_diff = max(diffs.values())
    worst = max(diffs, key=diffs.get)

    rows = [
        ('official devkit, 1st call (incl. numba JIT)', dev_cold),
        ('official devkit, 2nd call', dev_warm),
        ('t2r-plugin, 1st call', ours_cold),
        ('t2r-plugin, 2nd call', ours_warm),
    ]
    print(
        f'VoD evaluation of {args.frames} frames ({n_gt} ground-truth, {n_dt} predicted '
        f'boxes), {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs'
    )
    print(f'{"evaluator":<46}{"seconds":>10}{"vs devkit 2nd":>15}')
    for name, sec in rows:
        print(f'{name:<46}{sec:>10.2f}{dev_warm / sec:>14.1f}x')
    print(
        f'figures compared: {len(diffs)}; max |ours - devkit| = {max_diff:.2e} ({worst}); '
        f'identical: {sum(d == 0 for d in diffs.values())}/{len(diffs)}'
    )
    print(
        f'EAA mAP 3D (R11) {ours["EAA/mAP_3d_R11"]:.4f}, DCA mAP 3D (R11) '
        f'{ours["DCA/mAP_3d_R11"]:.4f}'
    )
    proc_diffs = {k: abs(proc_ours_figs[k] - v) for k, v in proc_dev_figs.items()}
    proc_ratio = proc_dev / proc_ours
    offsets = {k: ours[k] - ours_repository[k] for k in devkit}
    offset_key = max(offsets, key=lambda k: abs(offsets[k]))
    print(
        f"devkit='repository' vs 'pypi-1.0.3' (its +0.01 offsets) on these folders: max |diff| "
        f'{abs(offsets[offset_key]):.2f} AP ({offset_key}: {ours_repository[offset_key]:.2f} vs '
        f'{ours[offset_key]:.2f}); {sum(v != 0 for v in offsets.values())}/{len(offsets)} '
        'figures differ'
    )
    print(f'\nwhole processes (start-up, imports, parsing, evaluation){"seconds":>11}')
    print(f'{"official devkit (python -c Evaluation(...).evaluate)":<57}{proc_dev:>11.2f}')
    print(f'{"t2r eval":<57}{proc_ours:>11.2f}')
    print(
        f'ratio devkit / t2r eval: {proc_ratio:.1f}x; 11-point figures compared: '
        f'{len(proc_diffs)}, max |diff| = {max(proc_diffs.values()):.2e}'
    )

    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    report = dict(
        benchmark='metric_speed',
        command='benchmarks/metric_speed.py ' + ' '.join(sys.argv[1:] if argv is None else argv),
        measured_at=time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime()),
        load_average_1m=os.getloadavg()[0] if hasattr(os, 'getloadavg') else None,
        platform=platform.platform(),
        frames=args.frames,
        seed=args.seed,
        gt_boxes=n_gt,
        pred_boxes=n_dt,
        python=sys.version.split()[0],
        cpus=os.cpu_count(),
        seconds=dict(
            devkit_first=dev_cold,
            devkit_second=dev_warm,
            ours_first=ours_cold,
            ours_second=ours_warm,
        ),
        speedup_vs_devkit_second=dev_warm / ours_cold,
        speedup_vs_devkit_first=dev_cold / ours_cold,
        figures_compared=len(diffs),
        max_abs_diff=max_diff,
        worst_key=worst,
        whole_process=dict(
            t2r_eval_seconds=proc_ours,
            devkit_seconds=proc_dev,
            ratio=proc_ratio,
            figures_compared=len(proc_diffs),
            max_abs_diff=max(proc_diffs.values()),
        ),
        ours={k: ours[k] for k in devkit},
        devkit=devkit,
        devkit_variant=DEVKIT,
        repository_variant=dict(
            figures={k: ours_repository[k] for k in devkit},
            max_abs_diff_vs_pypi=abs(offsets[offset_key]),
            worst_key=offset_key,
            figures_differing=sum(v != 0 for v in offsets.values()),
        ),
    )
    with open(args.out, 'w') as f:
        json.dump(report, f, indent=2)
    print(f'wrote {args.out}')
    ok = (
        max_diff <= 0.01
        and dev_warm / ours_cold >= 10
        and proc_ratio >= 10
        and max(proc_diffs.values()) <= 0.01
    )
    print(
        'PASS' if ok else 'FAIL',
        '(targets: every figure within 0.01; >= 10x faster than the '
        "devkit's 2nd call, ours measured cold; whole process >= 10x faster than the "
        "devkit's whole process)",
    )
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
