"""VoD label folders that exercise every rule of the evaluation protocol, and the devkit.

:func:`random_label_frames` / :func:`write_label_folders`: VoD label folders (KITTI label
lines); :func:`run_vod_devkit`: the official VoD evaluation on such folders, every figure it
computes.
"""

from __future__ import annotations

import os
import os.path as osp
from typing import TYPE_CHECKING, Dict, List, Tuple

if TYPE_CHECKING:  # pragma: no cover
    pass

# --------------------------------------------------------------------------------------------
# VoD label folders (KITTI label lines) for the evaluation

_VOD_GT_CLASSES = [
    'Car',
    'Pedestrian',
    'Cyclist',
    'Van',
    'Person_sitting',
    'DontCare',
    'truck',
    'bicycle',
    'rider',
]
_VOD_GT_WEIGHTS = [0.3, 0.22, 0.18, 0.07, 0.05, 0.06, 0.04, 0.04, 0.04]
_VOD_DIMS = {  # (l, h, w) ranges
    'Car': ((3.4, 4.8), (1.4, 1.8), (1.6, 2.0)),
    'Van': ((4.5, 5.5), (1.9, 2.3), (1.8, 2.1)),
    'truck': ((6.0, 9.0), (2.5, 3.5), (2.3, 2.6)),
    'Pedestrian': ((0.4, 0.9), (1.5, 1.9), (0.4, 0.8)),
    'Person_sitting': ((0.6, 1.0), (1.0, 1.3), (0.5, 0.8)),
    'Cyclist': ((1.5, 2.0), (1.5, 1.9), (0.5, 0.8)),
    'bicycle': ((1.5, 1.9), (1.0, 1.2), (0.4, 0.6)),
    'rider': ((0.5, 0.9), (1.4, 1.8), (0.4, 0.7)),
}


def _label_line(name, trunc, occ, alpha, bbox, dims, loc, ry, score=None) -> str:
    """One KITTI label line; ``dims`` is (length, height, width), written as h, w, l."""
    length, height, width = dims
    fields = (
        [name, f'{trunc:.2f}', str(int(occ)), f'{alpha:.2f}']
        + [f'{v:.2f}' for v in bbox]
        + [f'{height:.2f}', f'{width:.2f}', f'{length:.2f}']
        + [f'{v:.2f}' for v in loc]
        + [f'{ry:.2f}']
    )
    if score is not None:
        fields.append(f'{score:.3f}')
    return ' '.join(fields)


def _random_image_box(rng) -> List[float]:
    x1 = rng.uniform(0, 1800)
    width = rng.uniform(15, 250)
    r = rng.random()
    height = rng.uniform(10, 39.5) if r < 0.12 else 40.0 if r < 0.16 else rng.uniform(41, 320)
    y1 = rng.uniform(0, 1216 - height)
    return [x1, y1, x1 + width, y1 + height]


def _random_gt_object(rng) -> dict:
    import numpy as np

    name = str(rng.choice(_VOD_GT_CLASSES, p=_VOD_GT_WEIGHTS))
    bbox = _random_image_box(rng)
    if name == 'DontCare':
        return dict(
            name=name,
            trunc=-1,
            occ=-1,
            alpha=-10,
            bbox=bbox,
            dims=(-1, -1, -1),
            loc=(-1000, -1000, -1000),
            ry=-10,
        )
    dims = tuple(rng.uniform(*r) for r in _VOD_DIMS[name])
    x = rng.uniform(-4.5, 4.5) if rng.random() < 0.6 else rng.uniform(-14, 14)
    z = rng.uniform(2, 24) if rng.random() < 0.6 else rng.uniform(20, 50)
    loc = (x, rng.uniform(1.0, 2.2), z)
    occ = rng.choice([0, 1, 2, 3, 4, 5], p=[0.5, 0.2, 0.12, 0.06, 0.06, 0.06])
    ry = rng.uniform(-np.pi, np.pi)
    alpha = ry - np.arctan2(x, z)
    return dict(
        name=name, trunc=rng.random(), occ=occ, alpha=alpha, bbox=bbox, dims=dims, loc=loc, ry=ry
    )


def _noisy_detection_of(rng, obj: dict, scale: float, wrong_class: float, small: float) -> dict:
    import numpy as np

    name = obj['name']
    r = rng.random()
    if r < wrong_class:
        name = str(rng.choice(['Car', 'Pedestrian', 'Cyclist']))
    elif r < wrong_class + 0.05 and name in ('Van', 'truck'):
        name = 'Car'
    elif r < wrong_class + 0.05 and name in ('Person_sitting', 'rider'):
        name = 'Pedestrian'
    elif r < wrong_class + 0.05 and name == 'bicycle':
        name = 'Cyclist'
    if name not in ('Car', 'Pedestrian', 'Cyclist'):
        name = 'Car'
    loc = np.array(obj['loc']) + rng.normal(0, scale, 3) * np.array([1.0, 0.3, 1.0])
    dims = np.abs(np.array(obj['dims']) * (1 + rng.normal(0, 0.12, 3))) + 0.05
    ry = obj['ry'] + rng.normal(0, 0.25) + (np.pi if rng.random() < 0.15 else 0.0)
    bbox = np.array(obj['bbox']) + rng.normal(0, 6 * scale, 4)
    if rng.random() < small:  # shrink under 40 px
        bbox[3] = bbox[1] + rng.uniform(5, 39)
    alpha = obj['alpha'] + rng.normal(0, 0.3) + (np.pi if rng.random() < 0.15 else 0.0)
    return dict(
        name=name,
        trunc=0.0,
        occ=0,
        alpha=alpha,
        bbox=list(bbox),
        dims=tuple(dims),
        loc=tuple(loc),
        ry=ry,
        score=round(rng.random(), 2),
    )


def _random_false_positive(rng) -> dict:
    import numpy as np

    name = str(rng.choice(['Car', 'Pedestrian', 'Cyclist', 'truck']))
    d = _VOD_DIMS[name]
    dims = tuple(rng.uniform(*r) for r in d)
    loc = (rng.uniform(-15, 15), rng.uniform(1.0, 2.2), rng.uniform(1, 55))
    ry = rng.uniform(-np.pi, np.pi)
    return dict(
        name=name,
        trunc=0.0,
        occ=0,
        alpha=ry - np.arctan2(loc[0], loc[2]),
        bbox=_random_image_box(rng),
        dims=dims,
        loc=loc,
        ry=ry,
        score=round(rng.random(), 2),
    )


def random_label_frames(
    seed: int,
    num_frames: int,
    wrong_class: float = 0.1,
    small: float = 0.08,
    duplicate: float = 0.2,
) -> List[Tuple[List[str], List[str]]]:
    """Random VoD label frames that exercise every rule of the devkit's protocol.

    Ground truth mixes the benchmark classes with neighbour classes (Van, Person_sitting),
    other VoD classes and DontCare regions; boxes lie inside and outside the driving
    corridor, some image boxes are under / exactly 40 px, some objects are occluded beyond
    level 4. Predictions are noisy copies (rotated, shifted, resized, sometimes of the wrong
    or a neighbour class, sometimes duplicated so they overlap), pure false positives, and
    small or far boxes; scores are rounded to 2 decimals so that ties occur. Some frames have
    no ground truth, some no detections.

    Args:
        seed: Seed of the generator.
        num_frames: Frames to make.
        wrong_class: Probability that a detection of an object carries a random class.
        small: Probability that its image box is shrunk under 40 px.
        duplicate: Probability of a second, overlapping detection of the object.

    Returns:
        ``num_frames`` pairs (ground-truth label lines, prediction label lines with a 16th
        score column).
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(num_frames):
        n_gt = 0 if rng.random() < 0.1 else int(rng.integers(1, 9))
        gts = [_random_gt_object(rng) for _ in range(n_gt)]
        dets = []
        if rng.random() >= 0.1:
            for obj in gts:
                if obj['name'] == 'DontCare':
                    if rng.random() < 0.5:  # a detection inside the DontCare region
                        fp = _random_false_positive(rng)
                        b = obj['bbox']
                        fp['bbox'] = [b[0] + 1, b[1] + 1, b[2] - 1, b[3] - 1]
                        dets.append(fp)
                    continue
                if rng.random() < 0.75:
                    dets.append(
                        _noisy_detection_of(
                            rng, obj, rng.choice([0.1, 0.3, 0.6]), wrong_class, small
                        )
                    )
                    if rng.random() < duplicate:  # an overlapping duplicate
                        dets.append(_noisy_detection_of(rng, obj, 0.3, wrong_class, small))
            dets += [_random_false_positive(rng) for _ in range(int(rng.poisson(2.0)))]
            rng.shuffle(dets)
        gt_lines = [
            _label_line(
                o['name'], o['trunc'], o['occ'], o['alpha'], o['bbox'], o['dims'], o['loc'], o['ry']
            )
            for o in gts
        ]
        dt_lines = [
            _label_line(
                o['name'],
                o['trunc'],
                o['occ'],
                o['alpha'],
                o['bbox'],
                o['dims'],
                o['loc'],
                o['ry'],
                o['score'],
            )
            for o in dets
        ]
        frames.append((gt_lines, dt_lines))
    return frames


def write_label_folders(root: str, frames, missing_pred_every: int = 0) -> Tuple[str, str]:
    """Write the frames of :func:`random_label_frames` as ``<root>/gt`` and ``<root>/pred``.

    Args:
        root: Folder to write into.
        frames: (ground-truth lines, prediction lines) per frame; files ``00000.txt`` ...
        missing_pred_every: When > 0, every ``missing_pred_every``-th prediction file is left
            out; otherwise frames without detections get an empty file.

    Returns:
        The ground-truth and prediction folders.
    """
    gt_dir, pred_dir = osp.join(root, 'gt'), osp.join(root, 'pred')
    os.makedirs(gt_dir, exist_ok=True)
    os.makedirs(pred_dir, exist_ok=True)
    for i, (gt_lines, dt_lines) in enumerate(frames):
        name = f'{i:05d}.txt'
        with open(osp.join(gt_dir, name), 'w') as f:
            f.write(''.join(line + '\n' for line in gt_lines))
        if missing_pred_every and i % missing_pred_every == 0:
            continue
        with open(osp.join(pred_dir, name), 'w') as f:
            f.write(''.join(line + '\n' for line in dt_lines))
    return gt_dir, pred_dir


#: Order of the figures that the devkit's ``do_eval`` returns.
_DEVKIT_DO_EVAL_FIELDS = ('2d', 'bev', '3d', 'aos', '2d_R40', 'bev_R40', '3d_R40', 'aos_R40')


def run_vod_devkit(gt_dir: str, pred_dir: str) -> Dict[str, float]:
    """Run the official VoD evaluation (PyPI ``vod-tudelft``) on two label folders.

    ``vod.evaluation.Evaluation(gt_dir).evaluate(pred_dir)`` runs as it is; its public result
    holds the 11-point 3D / BEV AP and AOS, and the other figures it computes alongside (2D
    AP, the 40-point figures) are read from its ``do_eval`` calls while it runs.

    Returns:
        ``{key: figure}`` in :mod:`t2r_plugin.evaluation.functional.vod_eval`'s keys:
        ``{EAA,DCA}/{Car,Pedestrian,Cyclist}_{3d,bev,2d,aos}_{R11,R40}``.

    Raises:
        ImportError: ``vod-tudelft`` is not installed.
    """
    from vod.evaluation import Evaluation, kitti_official_evaluate

    captured = []
    real_do_eval = kitti_official_evaluate.do_eval

    def recording_do_eval(*args, **kwargs):
        out = real_do_eval(*args, **kwargs)
        captured.append(out)
        return out

    kitti_official_evaluate.do_eval = recording_do_eval
    try:
        official = Evaluation(test_annotation_file=gt_dir).evaluate(
            result_path=pred_dir, current_class=[0, 1, 2]
        )
    finally:
        kitti_official_evaluate.do_eval = real_do_eval
    if len(captured) != 2:  # entire area, then the driving corridor
        raise RuntimeError(f'the devkit called do_eval {len(captured)} times, expected 2')
    figures = {}
    for area, dev_area, out in (('EAA', 'entire_area', captured[0]), ('DCA', 'roi', captured[1])):
        arrays = dict(zip(_DEVKIT_DO_EVAL_FIELDS, out))
        for j, cls in enumerate(('Car', 'Pedestrian', 'Cyclist')):
            for metric in ('3d', 'bev', '2d', 'aos'):
                r11 = float(arrays[metric][j, 0, 1])
                if metric != '2d' and not _same_figure(
                    r11, official[dev_area][f'{cls}_{metric}_all']
                ):
                    raise RuntimeError(f'{area}/{cls}_{metric}: recorded R11 {r11} is not public')
                figures[f'{area}/{cls}_{metric}_R11'] = r11
                figures[f'{area}/{cls}_{metric}_R40'] = float(arrays[f'{metric}_R40'][j, 0, 1])
    return figures


def _same_figure(a: float, b: float) -> bool:
    return (a != a and b != b) or abs(a - b) <= 1e-9
