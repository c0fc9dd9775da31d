"""A heatmap prior trained alone on a trained detector's cached features, in seconds.

``prompt_following.py`` trains a whole detector (minutes) before it can say whether a text
conditioning follows side, depth and motion. This probe takes one of its trained runs whose
text fusion sits in the backbone (e.g. GGF: ``<work-dir>/ggf``), runs its training set once
through the train pipeline and the counterfactual prompts of its first ``--val-frames``
validation frames, and caches per prompt the head's input, its heatmap logits, the referents'
target heatmaps, the prompt's tokens and the radar points. Then it trains
:class:`~t2r_plugin.models.text_fusion.PromptHeatmapPrior` variants alone on the cache
(``--steps`` Adam steps of batch 4, the head's Gaussian focal loss on ``heatmap + bias`` plus
the prior's own loss; the detector stays frozen) and reports, per variant, the counterfactual
contrasts of ``evaluate_prompt_following`` on a proxy of the decoded answers: at every object of
the frame, for every class, the largest ``σ(heatmap + bias)`` within one cell of its centre,
counted as an answer of that class when at least 0.1 (the demo's score threshold).

A proxy, not the benchmark: it ignores NMS, box regression and the detector learning with the
prior. The ``heatmap`` row is the frozen detector alone (as its own benchmark run says).

    python benchmarks/prompt_following.py --variants ggf --work-dir /tmp/pf    # once
    python benchmarks/prior_probe.py /tmp/pf/ggf --steps 400
"""

from __future__ import annotations

import argparse
import json
import os
import os.path as osp
import time
from pathlib import Path
from typing import Dict, List

import numpy as np
import torch

from common import machine_info, trained_run, write_json

#: Variants trained by default: name -> PromptHeatmapPrior options (on top of the sizes).
DEFAULT_PRIORS = {
    'words': dict(word_buckets=4096),
    'words+quantities+motion': dict(word_buckets=4096, quantity_buckets=1024, motion_map={}),
    'shipped (shared)': dict(
        word_buckets=4096, quantity_buckets=1024, motion_map={}, shared_coefficients=True
    ),
}
ATTRIBUTES = ('side', 'depth', 'motion', 'speed', 'class')


def build_cache(
    run_dir: str, val_frames: int, seed: int, train_prompts: int = 0
) -> Dict[str, object]:
    """Head inputs, heatmaps, targets, tokens and points of a trained run (see module doc)."""
    from mmdet3d.registry import DATASETS, MODELS
    from mmengine.config import Config
    from mmengine.dataset import pseudo_collate
    from mmengine.registry import init_default_scope
    from mmengine.runner import load_checkpoint

    import t2r_plugin.registration  # noqa: F401
    from t2r_plugin.datasets.synthetic import synthesize_frame
    from t2r_plugin.evaluation.functional.prompt_following import counterfactual_prompts

    init_default_scope('mmdet3d')
    config, checkpoint = trained_run(run_dir)
    cfg = Config.fromfile(config)
    model = MODELS.build(cfg.model)
    load_checkpoint(model, checkpoint, map_location='cpu', logger='silent')
    model.eval()
    if getattr(model, 'heatmap_prior', None) is not None:
        raise SystemExit(f'{run_dir}: the run has a heatmap prior already; give a GGF-like run')
    head = model.pts_bbox_head

    def run(batch, training):
        data = model.data_preprocessor(pseudo_collate(batch), training)
        inputs, samples = data['inputs'], data['data_samples']
        with torch.no_grad(), model.text_conditioning(samples, inputs=inputs) as text:
            feats = model.extract_feat(inputs, samples)
            feats = feats[1] if isinstance(feats, tuple) else feats
            outs = head(feats)
        base = torch.cat([o[0]['heatmap'] for o in outs], 1)
        return feats[0], base, text, inputs['points'], samples

    def empty():
        return dict(x=[], base=[], target=[], tokens=[], mask=[], prompts=[], points=[])

    for loader in ('train_dataloader', 'val_dataloader'):
        cfg[loader].dataset.data_root = cfg.data_root
    train = empty()
    ds = DATASETS.build(cfg.train_dataloader.dataset)
    order = np.random.default_rng(seed).permutation(len(ds))
    if train_prompts:
        order = order[:train_prompts]
    for k in range(0, len(order), 4):
        x, base, text, pts, samples = run([ds[int(i)] for i in order[k : k + 4]], True)
        gts = [s.gt_instances_3d for s in samples]
        pad = getattr(head, '_with_zero_velocity', None)
        gts = [pad(g) for g in gts] if pad is not None else gts
        with torch.no_grad():
            train['target'].append(torch.cat(head.get_targets(gts)[0], 1).half())
        _append(train, x, base, text, pts, [s.metainfo['prompt'] for s in samples])
    val_ds = DATASETS.build(cfg.val_dataloader.dataset)
    first = {}
    for i in range(len(val_ds)):
        first.setdefault(int(val_ds.get_data_info(i)['frame_id']), i)
    rng = np.random.default_rng(seed)
    cf = empty()
    cf.update(meta=[], objects={})
    for fid, i in list(first.items())[:val_frames]:
        frame = synthesize_frame(
            fid, seed=seed, sensor='radar_5frames', prompt_sampling='contrastive'
        )
        objects = [o.kinematics for o in frame.objects]
        cf['objects'][fid] = objects
        prompts = counterfactual_prompts(objects, rng).prompts
        item = val_ds[i]
        for j in range(0, len(prompts), 8):
            chunk = prompts[j : j + 8]
            batch = []
            for p in chunk:
                sample = item['data_samples'].clone()
                sample.set_metainfo(dict(prompt=p.text))
                batch.append(dict(inputs=item['inputs'], data_samples=sample))
            x, base, text, pts, _ = run(batch, False)
            _append(cf, x, base, text, pts, [p.text for p in chunk])
            cf['meta'].extend((fid, p) for p in chunk)
    for store in (train, cf):
        for key in ('x', 'base', 'target'):
            if store[key]:
                store[key] = torch.cat(store[key])
    return dict(train=train, cf=cf, pcr=list(cfg.point_cloud_range), run=run_dir)


def _append(store, x, base, text, points, prompts) -> None:
    store['x'].append(x.half())
    store['base'].append(base.half())
    store['tokens'].extend(list(text.tokens))
    store['mask'].extend(list(text.mask))
    store['points'].extend(points)
    store['prompts'].extend(prompts)


def _text(store, idx):
    from t2r_plugin.models import TextFeatures

    toks = [store['tokens'][i] for i in idx]
    length = max(t.shape[0] for t in toks)
    tokens = torch.zeros(len(idx), length, toks[0].shape[-1])
    mask = torch.zeros(len(idx), length, dtype=torch.bool)
    for j, i in enumerate(idx):
        tokens[j, : toks[j].shape[0]] = toks[j]
        mask[j, : store['mask'][i].shape[0]] = store['mask'][i]
    return TextFeatures(tokens, mask, tokens.mean(1))


def train_prior(cache, options: dict, steps: int, lr: float, seed: int):
    """A fresh prior trained ``steps`` Adam steps of batch 4 on the cached training prompts."""
    from mmdet3d.registry import MODELS

    tr = cache['train']
    torch.manual_seed(seed)
    cfg = dict(
        type='PromptHeatmapPrior',
        in_channels=tr['x'].shape[1],
        text_channels=tr['tokens'][0].shape[-1],
        num_classes=tr['base'].shape[1],
        point_cloud_range=cache['pcr'],
    )
    cfg.update(options)
    prior = MODELS.build(cfg)
    prior.init_weights()
    focal = MODELS.build(dict(type='mmdet.GaussianFocalLoss', reduction='mean'))
    opt = torch.optim.AdamW(prior.parameters(), lr=lr, weight_decay=5e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    n = tr['x'].shape[0]
    prior.train()
    done = 0
    while done < steps:
        perm = torch.randperm(n).tolist()
        for k in range(0, n - 3, 4):
            idx = perm[k : k + 4]
            bias = _bias(prior, tr, idx)
            base, target = tr['base'][idx].float(), tr['target'][idx].float()
            loss = 0.0
            for t in range(base.shape[1]):
                num_pos = max(target[:, t].eq(1).sum().item(), 1)
                pred = (base[:, t] + bias[:, t]).sigmoid().clamp(1e-4, 1 - 1e-4)
                own = (bias[:, t] + prior.init_logit).sigmoid().clamp(1e-4, 1 - 1e-4)
                loss = loss + focal(pred, target[:, t], avg_factor=num_pos)
                loss = loss + prior.loss_weight * focal(own, target[:, t], avg_factor=num_pos)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(prior.parameters(), 35)
            opt.step()
            sched.step()
            done += 1
            if done >= steps:
                break
    return prior.eval()


def _bias(prior, store, idx):
    pts = [store['points'][i] for i in idx] if prior.motion_map is not None else None
    x = store['x'][idx].float()
    return prior(x, _text(store, idx), [store['prompts'][i] for i in idx], pts)


def proxy_contrasts(cache, prior=None) -> Dict[str, Dict[str, float]]:
    """``{wording: {attribute: contrast}}`` of the proxy answers (module docstring)."""
    from t2r_plugin.evaluation.functional.prompt_following import PromptAnswer, summarize

    cf, pcr = cache['cf'], cache['pcr']
    classes = ('Pedestrian', 'Cyclist', 'Car')
    h, w = cf['x'].shape[-2:]
    answers: List[PromptAnswer] = []
    with torch.no_grad():
        for k in range(0, cf['x'].shape[0], 16):
            idx = list(range(k, min(k + 16, cf['x'].shape[0])))
            logits = cf['base'][idx].float()
            if prior is not None:
                logits = logits + _bias(prior, cf, idx)
            for j, i in enumerate(idx):
                fid, prompt = cf['meta'][i]
                scores = logits[j].sigmoid()
                centers, values, labels = [], [], []
                for o in cf['objects'][fid]:
                    col = int((o.x - pcr[0]) / (pcr[3] - pcr[0]) * w)
                    row = int((o.y - pcr[1]) / (pcr[4] - pcr[1]) * h)
                    if not (0 <= col < w and 0 <= row < h):
                        continue
                    window = scores[:, max(row - 1, 0) : row + 2, max(col - 1, 0) : col + 2]
                    for c, s in enumerate(window.amax((1, 2)).tolist()):
                        if s >= 0.1:
                            centers.append((o.x, o.y))
                            values.append(s)
                            labels.append(c)
                answers.append(
                    PromptAnswer(
                        fid,
                        prompt,
                        np.array(centers).reshape(-1, 2),
                        np.array(values, dtype=np.float64),
                        np.array(labels, dtype=np.int64),
                    )
                )
    # the benchmark's own pairing and pooling
    summary = summarize(answers, cf['objects'], classes)
    return {
        wording: {a: summary[wording][a]['contrast'] for a in ATTRIBUTES}
        for wording in ('grammar', 'paraphrase')
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument(
        'run', help='a trained run folder of prompt_following.py (config + checkpoint)'
    )
    parser.add_argument(
        '--val-frames', type=int, default=40, help='counterfactual pairs on N val frames'
    )
    parser.add_argument('--cache', help='cache file (built if missing; ~2.5 GB at demo size)')
    parser.add_argument('--steps', type=int, default=400, help='Adam steps of batch 4')
    parser.add_argument('--train-prompts', type=int, default=0, help='cache the first N only')
    parser.add_argument('--lr', type=float, default=2e-3)
    parser.add_argument('--seed', type=int, default=0, help="the run's data seed")
    parser.add_argument(
        '--repeats',
        type=int,
        default=1,
        help='train each variant this many times (init seeds seed, seed + 1, ...); the table '
        'gives the mean, the JSON every repeat',
    )
    parser.add_argument(
        '--prior',
        action='append',
        default=[],
        metavar='NAME=JSON',
        help='a prior variant (PromptHeatmapPrior options); default: ' + ', '.join(DEFAULT_PRIORS),
    )
    parser.add_argument('--out', help='results folder')
    args = parser.parse_args()
    from mmengine.registry import init_default_scope

    import t2r_plugin.registration  # noqa: F401

    init_default_scope('mmdet3d')
    t0 = time.time()
    if args.cache and osp.isfile(args.cache):
        cache = torch.load(args.cache, weights_only=False)  # our own file, written below
    else:
        cache = build_cache(args.run, args.val_frames, args.seed, args.train_prompts)
        if args.cache:
            torch.save(cache, args.cache + '.tmp')
            os.replace(args.cache + '.tmp', args.cache)
    priors = dict(DEFAULT_PRIORS)
    if args.prior:
        priors = {}
        for item in args.prior:
            name, _, options = item.partition('=')
            priors[name] = json.loads(options or '{}')
    if args.repeats < 1:
        raise SystemExit(f'--repeats must be at least 1, got {args.repeats}')
    rows = {'heatmap alone': proxy_contrasts(cache)}
    repeats: Dict[str, list] = {}
    seconds = {}
    for name, options in priors.items():
        t1 = time.time()
        repeats[name] = [
            proxy_contrasts(cache, train_prior(cache, options, args.steps, args.lr, args.seed + r))
            for r in range(args.repeats)
        ]
        seconds[name] = (time.time() - t1) / args.repeats
        rows[name] = {
            wording: {
                a: float(np.mean([res[wording][a] for res in repeats[name]])) for a in ATTRIBUTES
            }
            for wording in ('grammar', 'paraphrase')
        }
    print(
        f'Heatmap-prior probe on {args.run}: {cache["train"]["x"].shape[0]} training prompts, '
        f'{len(cache["cf"]["meta"])} counterfactual prompts, {args.steps} steps, mean of '
        f'{args.repeats} repeat(s); contrast grammar / paraphrase (0 text-blind, 1 perfect)'
    )
    print(f'{"":26}' + ''.join(f'{a:>15}' for a in ATTRIBUTES))
    for name, res in rows.items():
        cells = ''.join(
            f'{res["grammar"][a]:+7.2f}/{res["paraphrase"][a]:+6.2f}'.rjust(15) for a in ATTRIBUTES
        )
        print(f'{name[:26]:26}{cells}')
    result = dict(
        machine=machine_info('cpu'),
        settings=dict(
            run=args.run,
            steps=args.steps,
            lr=args.lr,
            # of the cache (a cache read from --cache keeps the counts it was built with)
            val_frames=len(cache['cf']['objects']),
            train_prompts=int(cache['train']['x'].shape[0]),
            repeats=args.repeats,
        ),
        priors=priors,
        contrasts=rows,
        repeats=repeats,
        train_seconds=seconds,
        total_seconds=time.time() - t0,
    )
    path = write_json('prior_probe', result, Path(args.out) if args.out else None)
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
