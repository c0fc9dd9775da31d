"""What a trained detector's head answers without its Prompt Heatmap Prior.

Takes a trained run of ``prompt_following.py`` whose detector has a heatmap prior (e.g.
``<work-dir>/ggf-php``), writes a copy of its checkpoint with the prior's coefficient layers
zeroed (its bias is then 0 at every cell, as at the start of training: the head's heatmap
alone) and asks both the same counterfactual prompt pairs
(:func:`~t2r_plugin.evaluation.functional.prompt_following.evaluate_prompt_following`): which
attributes the head follows by itself and which only the prior brings.

    python benchmarks/prior_ablation.py /tmp/pf/ggf-php /tmp/pf/data --val-frames 60
"""

from __future__ import annotations

import argparse
import os.path as osp
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import SENSOR, machine_info, trained_run, write_json  # noqa: E402


def zeroed_prior_checkpoint(checkpoint: str, out: str) -> int:
    """Write ``checkpoint`` with the prior's coefficient layers zeroed to ``out``; returns how
    many tensors were zeroed (0: the checkpoint has no heatmap prior, an error)."""
    from t2r_plugin.models.text_fusion.heatmap_prior import COEFFICIENT_LAYERS

    ckpt = torch.load(checkpoint, map_location='cpu', weights_only=False)  # our own run's file
    state = ckpt['state_dict']
    names = [
        k for k in state if k.startswith('heatmap_prior.') and k.split('.')[1] in COEFFICIENT_LAYERS
    ]
    if not names:
        raise SystemExit(f'{checkpoint}: no heatmap_prior coefficient layers to zero')
    for k in names:
        state[k] = torch.zeros_like(state[k])
    torch.save(ckpt, out)
    return len(names)


def main() -> None:
    from mmengine.config import Config

    from t2r_plugin.evaluation.functional.prompt_following import (
        evaluate_prompt_following,
        format_contrasts,
    )

    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('run', help='a trained run folder (config + iter_*.pth) with a prior')
    parser.add_argument('data_root', help="the run's synthetic set (prompt_following's data/)")
    parser.add_argument('--val-frames', type=int, default=60)
    parser.add_argument('--seed', type=int, default=0, help="the set's seed")
    parser.add_argument('--prompt-sampling', default='contrastive')
    parser.add_argument('--out', type=Path, default=None, help='results folder')
    args = parser.parse_args()
    config, checkpoint = trained_run(args.run)
    cfg = Config.fromfile(config)
    if 'heatmap_prior' not in cfg.model:
        raise SystemExit(f'{config}: the model has no heatmap_prior')
    t0 = time.time()
    summaries = {}
    with tempfile.TemporaryDirectory() as tmp:
        zeroed = osp.join(tmp, 'zeroed.pth')
        count = zeroed_prior_checkpoint(checkpoint, zeroed)
        for name, ckpt in (('with its prior', checkpoint), ('prior zeroed', zeroed)):
            res = evaluate_prompt_following(
                cfg,
                ckpt,
                args.data_root,
                args.seed,
                SENSOR,
                max_frames=args.val_frames,
                prompt_sampling=args.prompt_sampling,
            )
            summaries[name] = res['summary']
    for wording in ('grammar', 'paraphrase'):
        print('\n'.join(format_contrasts(summaries, wording)))
    path = write_json(
        'prior_ablation',
        dict(
            machine=machine_info('cpu'),
            settings=dict(
                run=args.run, checkpoint=checkpoint, val_frames=args.val_frames, seed=args.seed
            ),
            zeroed_tensors=count,
            prompt_following=summaries,
            seconds=time.time() - t0,
        ),
        args.out,
    )
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
