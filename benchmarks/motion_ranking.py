"""How well a trained Prompt Heatmap Prior ranks a frame's objects for motion prompts.

A relative prior (``suppress='below-best'``) keeps the head's score at the prompt's best cell and
lowers the rest, so what it must do is rank: under "the cars approaching us" an approaching
car's centre cell above every other car's. For the grammar's motion prompts of the
counterfactual pairs on a trained run's val frames
(:func:`~t2r_plugin.evaluation.functional.prompt_following.counterfactual_prompts`), this
prints per motion value the share of (referent, other object of the asked class) pairs of a
frame in which the referent's centre cell gets the larger output, and the share of prompts
whose best-scored object of the class is a referent (``best object``: what a prompt answered
with one box needs), for:

* ``prior``: the prior's output as trained;
* ``head alone`` / ``head + prior``: the head's own heatmap logit at the cell, and that plus the
  prior (the logit the boxes are decoded from): whether the head's scores undo the prior's
  ranking;
* ``motion term``: the prior with its place, content and quantity coefficient layers zeroed
  (what its motion coefficients alone rank);
* ``linear ceiling``: a logistic regression (one value against the rest, standardised
  channels, L2 1e-3) fitted on the prior's own radar motion map
  (:func:`~t2r_plugin.models.layers.radar_motion.radar_motion_map`, its options) at the centre
  cells of the training frames' objects: what a linear read-out of those channels can rank.
* ``mlp ceiling``: the same with a one-hidden-layer network (32 ReLU units, L2 1e-3) in place
  of the regression: whether the channels hold more than a linear read-out of them ranks.
* ``ceiling + k5,k7`` (with ``--ceiling-kernels 5 7``): the same regression with the plain
  channels (no extremes) of those wider windows added to its features.
* ``ceiling + doppler_profile=True,...`` (with ``--ceiling-motion-map doppler_profile=True
  profile_kernel=7``): the same regression on the motion map with these options over the
  prior's: whether further channels hold more of the motion.
* ``prompt discriminant``: :class:`~t2r_plugin.models.text_fusion.motion_discriminant.
  WordMotionDiscriminant` (the prior's ``motion_discriminant``, shrinkage 5, ridge 0.1) fed
  with the training frames' prompts only: per prompt its referents against the referents of
  the frame's other prompts that it leaves out (``frame_distractors``), each under the
  prompt's hashed words; then a val prompt's score of each object. The labels a training run
  has, fitted in closed form.

    python benchmarks/motion_ranking.py DIR/ggf-php-motion3-ext7 DIR/data --seed 0
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import SENSOR, machine_info, trained_run, write_json  # noqa: E402

MOTIONS = ('approaching', 'moving_away', 'crossing', 'stationary')
#: Coefficient layers zeroed for the motion term alone (the words' place rows too).
NON_MOTION_LAYERS = ('w_place', 'w_content', 'w_quantity', 'quantity_coefficients')


def frame_ids(data_root: str, split: str, limit: int) -> List[int]:
    """The first ``limit`` frame indices of a split of the synthetic set."""
    from t2r_plugin.io.vod_release import read_split

    return [
        int(f) for f in read_split(str(Path(data_root) / SENSOR / 'ImageSets' / f'{split}.txt'))
    ][:limit]


def centre_cell(obj, pcr: Sequence[float], height: int, width: int):
    """``(row, col)`` of an object's BEV centre on the map, or None outside it."""
    col = int(np.floor((obj.x - pcr[0]) / (pcr[3] - pcr[0]) * width))
    row = int(np.floor((obj.y - pcr[1]) / (pcr[4] - pcr[1]) * height))
    return (row, col) if 0 <= row < height and 0 <= col < width else None


def in_range(points: np.ndarray, pcr: Sequence[float]) -> torch.Tensor:
    """The points inside the range, as the pipeline's ``PointsRangeFilter`` keeps them."""
    from mmdet3d.structures import LiDARPoints

    p = torch.from_numpy(np.asarray(points, dtype=np.float32))
    return p[LiDARPoints(p, points_dim=p.shape[1]).in_range_3d(list(pcr))]


def _fit_standardised(x, y, params, logit, penalised, l2: float, max_iter: int):
    """Full-batch L-BFGS of ``logit(z; params)`` on the standardised features ``z`` of ``x``
    against ``y`` (binary cross-entropy, L2 ``l2`` on ``penalised``); returns the fitted logit
    of one feature row."""
    xt = torch.from_numpy(x).double()
    mean, std = xt.mean(0), xt.std(0).clamp(min=1e-6)
    z = (xt - mean) / std
    target = torch.from_numpy(y.astype(np.float64))
    opt = torch.optim.LBFGS(params, max_iter=max_iter, line_search_fn='strong_wolfe')

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logit(z), target)
        loss = loss + l2 * sum((q**2).sum() for q in penalised)
        loss.backward()
        return loss

    opt.step(closure)
    return lambda f: float(logit((torch.from_numpy(f).double() - mean) / std).detach())


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-3):
    """A standardised logistic regression ``y ~ x`` (full-batch L-BFGS); returns its logit."""
    w = torch.zeros(x.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros((), dtype=torch.float64, requires_grad=True)
    return _fit_standardised(x, y, [w, b], lambda z: z @ w + b, [w], l2, max_iter=500)


def fit_mlp(x: np.ndarray, y: np.ndarray, hidden: int = 32, l2: float = 1e-3, seed: int = 0):
    """A standardised one-hidden-layer network ``y ~ x`` (``hidden`` ReLU units, full-batch
    L-BFGS, L2 ``l2`` on its weights); returns its logit. What a non-linear read-out of the
    same channels can rank."""
    gen = torch.Generator().manual_seed(seed)
    m = x.shape[1]
    w1 = (torch.randn(m, hidden, generator=gen, dtype=torch.float64) / m**0.5).requires_grad_()
    b1, w2 = (torch.zeros(hidden, dtype=torch.float64, requires_grad=True) for _ in range(2))
    b2 = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    return _fit_standardised(
        x,
        y,
        [w1, b1, w2, b2],
        lambda z: torch.relu(z @ w1 + b1) @ w2 + b2,
        [w1, w2],
        l2,
        max_iter=1000,
    )


def stack_cells(cells: List[torch.Tensor], channels: int) -> torch.Tensor:
    """``(N, M)`` from N cells' ``(M,)`` channels (``(0, M)`` for none)."""
    return torch.stack(cells) if cells else torch.zeros(0, channels)


def class_cells(objects, category: str, pcr: Sequence[float], height: int, width: int):
    """``(index, (row, col))`` of the objects of ``category`` whose centre is on the map."""
    for i, o in enumerate(objects):
        cell = centre_cell(o, pcr, height, width)
        if o.category == category and cell is not None:
            yield i, cell


def pair_accuracy(
    records: Sequence[Tuple[str, List[int], Dict[int, float]]],
) -> Dict[str, Tuple[float, int]]:
    """Per motion value ``(share of (referent, other) pairs ranked right, pairs)``."""
    right = {m: 0 for m in MOTIONS}
    total = {m: 0 for m in MOTIONS}
    for value, referents, scores in records:
        for r in (i for i in scores if i in referents):
            for o in (i for i in scores if i not in referents):
                right[value] += scores[r] > scores[o]
                total[value] += 1
    return {m: (right[m] / total[m] if total[m] else float('nan'), total[m]) for m in MOTIONS}


def top1_accuracy(
    records: Sequence[Tuple[str, List[int], Dict[int, float]]],
) -> Dict[str, Tuple[float, int]]:
    """Per motion value ``(share of prompts whose best-scored object is a referent, prompts)``.

    Only prompts with a referent and another object of the class on the map count: what a
    prompt answered with one box needs, and far stricter than the pairs (a referent must beat
    every other object at once).
    """
    right = {m: 0 for m in MOTIONS}
    total = {m: 0 for m in MOTIONS}
    for value, referents, scores in records:
        if not any(i in referents for i in scores) or all(i in referents for i in scores):
            continue
        right[value] += max(scores, key=scores.get) in referents
        total[value] += 1
    return {m: (right[m] / total[m] if total[m] else float('nan'), total[m]) for m in MOTIONS}


def main(argv: Optional[List[str]] = None) -> None:
    from mmengine.config import Config, DictAction

    from t2r_plugin.apis import Talk2RadarInferencer
    from t2r_plugin.datasets.synthetic import synthesize_frame
    from t2r_plugin.evaluation.functional.prompt_following import counterfactual_prompts
    from t2r_plugin.models.layers.radar_motion import radar_motion_map
    from t2r_plugin.models.text_fusion.heatmap_prior import hashed_word_ids
    from t2r_plugin.models.text_fusion.motion_discriminant import WordMotionDiscriminant

    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('run', help='a trained run folder (config + iter_*.pth) with a prior')
    parser.add_argument('data_root', help="the run's synthetic set (prompt_following's data/)")
    parser.add_argument('--seed', type=int, default=0, help="the set's seed")
    parser.add_argument('--prompt-sampling', default='contrastive')
    parser.add_argument('--val-frames', type=int, default=90)
    parser.add_argument('--train-frames', type=int, default=360)
    parser.add_argument(
        '--ceiling-kernels',
        type=int,
        nargs='+',
        default=[],
        help='a further linear ceiling whose features add the plain channels of these window '
        'sizes (e.g. 5 7): whether wider windows hold more of the motion',
    )
    parser.add_argument(
        '--ceiling-motion-map',
        nargs='+',
        action=DictAction,
        default={},
        help='a further linear ceiling on the motion map with these radar_motion_map options '
        "over the prior's (e.g. doppler_profile=True profile_kernel=7)",
    )
    parser.add_argument('--out', type=Path, default=None, help='results folder')
    args = parser.parse_args(argv)
    if any(k < 1 or k % 2 == 0 for k in args.ceiling_kernels):
        parser.error(f'--ceiling-kernels: odd window sizes >= 1, got {args.ceiling_kernels}')
    try:  # the options' names and values, before anything loads
        radar_motion_map([None], [0, 0, 0, 1, 1, 1], 1, 1, **args.ceiling_motion_map)
    except (TypeError, ValueError) as err:
        parser.error(f'--ceiling-motion-map: {err}')
    t0 = time.time()
    config, checkpoint = trained_run(args.run)
    cfg = Config.fromfile(config)
    prior_cfg = cfg.model.get('heatmap_prior')
    if not prior_cfg or not prior_cfg.get('motion_map'):
        raise SystemExit(f'{config}: the model has no heatmap_prior with a motion_map')
    inferencer = Talk2RadarInferencer(cfg, checkpoint, device='cpu')
    prior = inferencer.model.heatmap_prior
    trained = copy.deepcopy(prior.state_dict())
    pcr = list(prior.point_cloud_range)

    def frame(index):
        return synthesize_frame(
            index,
            seed=args.seed,
            sensor=SENSOR,
            prompts_per_frame=3,
            prompt_sampling=args.prompt_sampling,
        )

    def motion_only() -> None:
        prior.load_state_dict(trained)
        with torch.no_grad():
            for name in NON_MOTION_LAYERS:
                layer = getattr(prior, name, None)
                if layer is not None:
                    layer.weight.zero_()
                    if getattr(layer, 'bias', None) is not None:
                        layer.bias.zero_()
            if getattr(prior, 'word_coefficients', None) is not None:
                rows = prior.word_coefficients.weight.view(
                    -1, prior.num_coef, prior.num_position + prior.num_motion_read
                )
                rows[:, :, : prior.num_position] = 0

    outputs: List[torch.Tensor] = []
    prior.register_forward_hook(lambda module, inputs, out: outputs.append(out.detach()))
    # the head's own heatmaps, before the detector's hook adds the prior (tasks in class order)
    heads: List[torch.Tensor] = []
    inferencer.model._prior_head.register_forward_hook(
        lambda module, inputs, out: heads.append(
            torch.cat([levels[0]['heatmap'] for levels in out], dim=1).detach()
        ),
        prepend=True,
    )
    names = inferencer.class_names
    records = {'prior': [], 'motion term': [], 'head alone': [], 'head + prior': []}
    val_frames = []
    rng = np.random.default_rng(args.seed)
    for index in frame_ids(args.data_root, 'val', args.val_frames):
        fr = frame(index)
        objects = [o.kinematics for o in fr.objects]
        prompts = [
            p
            for p in counterfactual_prompts(objects, rng).prompts
            if p.attribute == 'motion' and p.wording == 'grammar'
        ]
        if not prompts:
            continue
        val_frames.append((fr, objects, prompts))
        path = Path(args.data_root) / SENSOR / 'training' / 'velodyne' / f'{index:05d}.bin'
        for key in ('prior', 'motion term'):
            prior.load_state_dict(trained) if key == 'prior' else motion_only()
            outputs.clear()
            heads.clear()
            inferencer(str(path), [p.text for p in prompts])
            maps = {key: torch.cat(outputs)}
            if key == 'prior':
                maps['head alone'] = torch.cat(heads)
                maps['head + prior'] = maps['head alone'] + maps['prior']
            for name, per_prompt in maps.items():
                for p, out in zip(prompts, per_prompt):
                    channel = names.index(p.category)
                    scores = {
                        i: float(out[channel, r, c])
                        for i, (r, c) in class_cells(objects, p.category, pcr, *out.shape[1:])
                    }
                    records[name].append((p.value, p.referents, scores))
    height, width = outputs[0].shape[-2:]
    options = dict(prior.motion_map)
    wide = dict(options, extremes=False, extremes_kernel=None)  # the wider windows' means
    # further ceilings: name -> the features of a frame's clipped cloud beside the prior's map
    further = {}
    if args.ceiling_kernels:
        further['ceiling + k' + ',k'.join(map(str, args.ceiling_kernels))] = lambda pts, m: (
            torch.cat(
                [m]
                + [
                    radar_motion_map(pts, pcr, height, width, **dict(wide, kernel=k))[0]
                    for k in args.ceiling_kernels
                ]
            )
        )
    if args.ceiling_motion_map:
        extra = dict(options, **args.ceiling_motion_map)
        name = 'ceiling + ' + ','.join(f'{k}={v}' for k, v in args.ceiling_motion_map.items())
        further[name] = lambda pts, m: radar_motion_map(pts, pcr, height, width, **extra)[0]

    def frame_features(fr):
        """A frame's motion map (the prior's options) and the further ceilings' features, from
        one clipped cloud."""
        points = [in_range(fr.points, pcr)]
        m = radar_motion_map(points, pcr, height, width, **options)[0]
        return m, {name: features(points, m) for name, features in further.items()}

    feats, labels = [], []
    further_feats = {name: [] for name in further}
    buckets = prior.word_buckets or 4096
    m_channels = int(prior.num_motion)
    disc = WordMotionDiscriminant(buckets, m_channels)
    for index in frame_ids(args.data_root, 'train', args.train_frames):
        fr = frame(index)
        m, extra_maps = frame_features(fr)
        cells = {}
        for i, o in enumerate(fr.objects):
            cell = centre_cell(o.kinematics, pcr, height, width)
            if cell is not None:
                cells[i] = m[:, cell[0], cell[1]]
                feats.append(cells[i].numpy())
                labels.append(MOTIONS.index(o.kinematics.motion))
                for name, f in extra_maps.items():
                    further_feats[name].append(f[:, cell[0], cell[1]].numpy())
        for p in fr.prompts:  # what a training run sees: referents and frame distractors
            others = {j for q in fr.prompts if q is not p for j in q.referents}
            others -= set(p.referents)
            disc.observe(
                [hashed_word_ids(p.text, buckets)],
                [stack_cells([cells[j] for j in p.referents if j in cells], m_channels)],
                [stack_cells([cells[j] for j in sorted(others) if j in cells], m_channels)],
            )
    feats, labels = np.array(feats), np.array(labels)
    scorers = {m: fit_logistic(feats, labels == k) for k, m in enumerate(MOTIONS)}
    mlp_scorers = {m: fit_mlp(feats, labels == k) for k, m in enumerate(MOTIONS)}
    records['linear ceiling'], records['mlp ceiling'], records['prompt discriminant'] = [], [], []
    further_scorers = {
        name: {m: fit_logistic(np.array(f), labels == k) for k, m in enumerate(MOTIONS)}
        for name, f in further_feats.items()
    }
    for name in further:
        records[name] = []
    for fr, objects, prompts in val_frames:
        m, extra_maps = frame_features(fr)
        for p in prompts:
            scores, mlp_scores, prompt_scores = {}, {}, {}
            further_scores = {name: {} for name in further}
            score_map = disc.score(m[None], [hashed_word_ids(p.text, buckets)])[0]
            for i, (r, c) in class_cells(objects, p.category, pcr, height, width):
                scores[i] = scorers[p.value](m[:, r, c].numpy())
                mlp_scores[i] = mlp_scorers[p.value](m[:, r, c].numpy())
                prompt_scores[i] = float(score_map[r, c])
                for name, f in extra_maps.items():
                    further_scores[name][i] = further_scorers[name][p.value](f[:, r, c].numpy())
            records['linear ceiling'].append((p.value, p.referents, scores))
            records['mlp ceiling'].append((p.value, p.referents, mlp_scores))
            records['prompt discriminant'].append((p.value, p.referents, prompt_scores))
            for name, sc in further_scores.items():
                records[name].append((p.value, p.referents, sc))
    table = {key: pair_accuracy(recs) for key, recs in records.items()}
    top1 = {key: top1_accuracy(recs) for key, recs in records.items()}
    for title, count, figures in (('pairs', 'pairs', table), ('best object', 'prompts', top1)):
        print(f'share of {title} ranked right')
        print(f'{"motion value":14s}{count:>8s}' + ''.join(f'{k:>20s}' for k in figures))
        for m in MOTIONS:
            print(
                f'{m:14s}{figures["prior"][m][1]:8d}'
                + ''.join(f'{figures[k][m][0]:20.3f}' for k in figures)
            )
    path = write_json(
        'motion_ranking',
        dict(
            machine=machine_info('cpu'),
            settings=dict(
                run=args.run,
                checkpoint=checkpoint,
                seed=args.seed,
                val_frames=args.val_frames,
                train_frames=args.train_frames,
                ceiling_kernels=args.ceiling_kernels,
                ceiling_motion_map=args.ceiling_motion_map,
                fitted_objects=len(labels),
            ),
            pair_accuracy={
                k: {m: dict(accuracy=a, pairs=n) for m, (a, n) in v.items()}
                for k, v in table.items()
            },
            top1_accuracy={
                k: {m: dict(accuracy=a, prompts=n) for m, (a, n) in v.items()}
                for k, v in top1.items()
            },
            seconds=time.time() - t0,
        ),
        args.out,
    )
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
