"""Speed of the VoD evaluation: t2r-plugin's ``evaluate_label_folders`` vs the official devkit.

Writes a Talk2Radar-sized validation set (1,296 frames by default) of synthetic KITTI label
folders: ground truth with 1-11 referred objects per frame (Car, Pedestrian, Cyclist, some Van,
Person_sitting and DontCare), and detector-like predictions (noisy true detections plus
low-scoring false positives, 16th score column). Both evaluators run on the same folders in this
process; the devkit (``vod.evaluation.Evaluation``) twice, because its first call includes numba
compilation. Prints a table, checks that every figure agrees (11-point figures from the devkit's
result, 40-point ones from its ``do_eval``), writes ``benchmarks/results/metric_speed.json``.

    .venv/bin/python benchmarks/metric_speed.py [--frames 1296] [--seed 0]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import sys
import tempfile
import time

import numpy as np

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'results')
CLASSES = ('Car', 'Pedestrian', 'Cyclist')
DIMS = {'Car': (4.3, 1.6, 1.8), 'Van': (5.0, 2.1, 1.9), 'Pedestrian': (0.7, 1.7, 0.6),
        'Person_sitting': (0.8, 1.2, 0.6), 'Cyclist': (1.8, 1.7, 0.6)}
P2 = np.array([[1495.47, 0, 961.27], [0, 1495.47, 624.90], [0, 0, 1]])


def _image_box(loc, dims):
    """Image box of the box's bounding sphere projected with P2 (fast and plausible)."""
    x, y, z = loc
    l, h, w = dims
    r = 0.5 * np.hypot(l, w)
    u0, u1 = P2[0, 0] * (x - r) / z + P2[0, 2], P2[0, 0] * (x + r) / z + P2[0, 2]
    v0, v1 = P2[1, 1] * (y - h) / z + P2[1, 2], P2[1, 1] * y / z + P2[1, 2]
    return [max(u0, 0), max(v0, 0), min(u1, 1936), min(v1, 1216)]


def _line(name, occ, alpha, bbox, dims, loc, ry, score=None):
    l, h, w = dims
    vals = [name, '0.00', str(occ), f'{alpha:.2f}'] + [f'{v:.2f}' for v in bbox] + \
        [f'{h:.2f}', f'{w:.2f}', f'{l:.2f}'] + [f'{v:.2f}' for v in loc] + [f'{ry:.2f}']
    if score is not None:
        vals.append(f'{score:.4f}')
    return ' '.join(vals)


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
            alpha = ry - np.arctan2(loc[0], loc[2])
            bbox = _image_box(loc, dims)
            gt.append(_line(name, int(rng.integers(0, 3)), alpha, bbox, dims, loc, ry))
            if rng.random() < 0.7:
                name_d = {'Van': 'Car', 'Person_sitting': 'Pedestrian'}.get(name, name)
                loc_d = np.array(loc) + rng.normal(0, 0.3, 3) * [1, 0.2, 1]
                dims_d = np.array(dims) * rng.uniform(0.85, 1.15, 3)
                ry_d = ry + rng.normal(0, 0.2)
                dt.append(_line(name_d, 0, ry_d - np.arctan2(loc_d[0], loc_d[2]),
                                _image_box(loc_d, dims_d), dims_d, loc_d, ry_d,
                                rng.uniform(0.3, 1.0)))
        if rng.random() < 0.1:
            gt.append(_line('DontCare', -1, -10, [800, 500, 900, 600], (-1, -1, -1),
                            (-1000, -1000, -1000), -10))
        for _ in range(int(rng.integers(5, 25))):          # low-scoring false positives
            name = str(rng.choice(CLASSES))
            dims = tuple(np.array(DIMS[name]) * rng.uniform(0.9, 1.1, 3))
            loc = (rng.uniform(-12, 12), rng.uniform(1.2, 2.0), rng.uniform(3, 50))
            ry = rng.uniform(-np.pi, np.pi)
            dt.append(_line(name, 0, ry - np.arctan2(loc[0], loc[2]), _image_box(loc, dims),
                            dims, loc, ry, rng.uniform(0.0, 0.5)))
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
                result_path=pred_dir, current_class=[0, 1, 2])
        seconds = time.perf_counter() - start
    finally:
        official.do_eval = real
    figures = {}
    for area, dev_area, out in (('EAA', 'entire_area', captured[0]),
                                ('DCA', 'roi', captured[1])):
        r40 = dict(zip(('3d', 'aos', 'bev'), (out[6], out[7], out[5])))
        for j, cls in enumerate(CLASSES):
            for m in ('3d', 'bev', 'aos'):
                figures[f'{area}/{cls}_{m}_R11'] = float(res[dev_area][f'{cls}_{m}_all'])
                figures[f'{area}/{cls}_{m}_R40'] = float(r40[m][j, 0, 1])
    return seconds, figures


def run_ours(gt_dir: str, pred_dir: str):
    from t2r_plugin.evaluation.vod_eval import evaluate_label_folders
    start = time.perf_counter()
    res = evaluate_label_folders(gt_dir, pred_dir)
    return time.perf_counter() - start, res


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
    assert devkit == devkit2
    diffs = {k: abs(ours[k] - v) for k, v in devkit.items()}
    max_diff = max(diffs.values())
    worst = max(diffs, key=diffs.get)

    rows = [('official devkit, 1st call (incl. numba JIT)', dev_cold),
            ('official devkit, 2nd call', dev_warm),
            ('t2r-plugin, 1st call', ours_cold), ('t2r-plugin, 2nd call', ours_warm)]
    print(f'VoD evaluation of {args.frames} frames ({n_gt} ground-truth, {n_dt} predicted '
          f'boxes), {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs')
    print(f"{'evaluator':<46}{'seconds':>10}{'vs devkit 2nd':>15}")
    for name, sec in rows:
        print(f'{name:<46}{sec:>10.2f}{dev_warm / sec:>14.1f}x')
    print(f'figures compared: {len(diffs)}; max |ours - devkit| = {max_diff:.2e} ({worst}); '
          f'identical: {sum(d == 0 for d in diffs.values())}/{len(diffs)}')
    print(f"EAA mAP 3D (R11) {ours['EAA/mAP_3d_R11']:.4f}, DCA mAP 3D (R11) "
          f"{ours['DCA/mAP_3d_R11']:.4f}")

    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    report = dict(
        frames=args.frames, seed=args.seed, gt_boxes=n_gt, pred_boxes=n_dt,
        python=sys.version.split()[0], cpus=os.cpu_count(),
        seconds=dict(devkit_first=dev_cold, devkit_second=dev_warm, ours_first=ours_cold,
                     ours_second=ours_warm),
        speedup_vs_devkit_second=dev_warm / ours_cold,
        speedup_vs_devkit_first=dev_cold / ours_cold,
        figures_compared=len(diffs), max_abs_diff=max_diff, worst_key=worst,
        ours={k: ours[k] for k in devkit}, devkit=devkit)
    with open(args.out, 'w') as f:
        json.dump(report, f, indent=2)
    print(f'wrote {args.out}')
    ok = max_diff <= 0.01 and dev_warm / ours_cold >= 10
    print('PASS' if ok else 'FAIL', '(target: every figure within 0.01, >= 10x faster than the '
          'devkit\'s 2nd call, ours measured cold)')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
