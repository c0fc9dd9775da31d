"""Counterfactual prompt following: does the answer move when the prompt's place, depth, motion,
speed or class changes? GGF vs Place-Gated Fusion (PGF) vs HDP / MHCA, same budget.

Writes a synthetic Talk2Radar set (as ``grounding.py``: 60 / 15 / 25 % train / val / test
frames, 3 prompts each), trains every variant for ``--iters`` iterations (batch 4, same seed)
with mmengine's Runner, evaluates it with ``Talk2RadarMetric`` (EAA / DCA 3D mAP on the val
prompts), then asks the first ``--val-frames`` validation frames counterfactual prompt pairs
(:mod:`t2r_plugin.evaluation.functional.prompt_following`): the same class on the left / on
the right,
5-15 m / 25-40 m ahead, approaching / moving away / crossing / stationary, slower than 1 m/s /
faster than 3 m/s, and one class / another, in the grammar's wording and in a paraphrase set
the generator never writes. Per attribute: the contrast (score-weighted share of answers with
the asked value under the prompt asking for it, minus under the opposite prompt, pooled over
frames; 0 text-blind, 1 perfect) and the referent-level AP of the attribute's prompts.

Cost: the training step (batch 4 of the training set, forward + backward) and the inference of
one frame with 8 prompts (``predict_prompts``), every variant timed in turns, median of
``--reps`` rounds.

Variants: ``ggf`` (the demo-size T-RadarNet, the paper's GGF), ``pgf`` (the same detector with
``PlaceGatedFusion``: the shipped ``configs/demo/*_pgf_*`` config), ``pgf-grouped`` (PGF trained
with ``FrameGroupedSampler``: the prompts of a frame one after another), ``ggf-php`` (GGF plus
the Prompt Heatmap Prior and the referent loss on frame distractors: the shipped
``configs/demo/*_ggf-php_*``, its radar motion map over 7 x 7 head cells with the window's
extremes and the head's heatmap loss before the prior), ``ggf-php-motion3`` (the same with a
3 x 3 motion window without extremes), ``ggf-php-motion3-ext7`` (the means over 3 x 3 cells, the
extremes over 7 x 7), ``ggf-php-gate`` (``suppress='gate'``: the head's
heatmap plus ``log σ`` of a gate trained at the referents and distractors, the prior at the
detector's learning rate), ``ggf-php-gate-negatives`` (its loss also 0 at the head's
answers no referent explains, ``gate_negative_score=0.1``), ``ggf-php-gate-power{2,4}-at-test``
(the gate's checkpoint with ``gate_power`` 2 or 4), ``ggf-php-gate-lr2.5`` (the prior at 2.5x
the learning rate), ``ggf-php-gate-answers`` (the gate's loss also at every cell, weighted by
the head's probability: ``gate_answer_weight=1``; ``-lr2.5``, ``-power{2,4}-at-test``),
``ggf-php-gate-tables5`` (the gate with the prior's hashed word and quantity tables at 5x),
``ggf-php-motion3-ext7-{scale0,scale0.5,margin1,candidates}-at-test`` (the 3 x 3 / 7 x 7
checkpoint read with ``test_scale`` 0 (the head alone) or 0.5, ``test_best_margin=1``, or
relative to the best of the head's candidates, ``candidate_score=0.2``),
``ggf-php-motion3-ext7-detach`` (``detach_head=True``: the sum's losses train the prior only;
``-scale{0,0.5}-at-test``), ``ggf-php-no-base-loss`` (the shipped form without the head's loss
before the prior), ``ggf-php-previous`` (the previous shipped form: 3 x 3, no loss before the
prior) and, each measured against that previous form: ``ggf-php-no-referents`` (without the
referent loss and the distractors), ``ggf-php-additive`` (the prior's additive bias and its own
heatmap loss), ``ggf-php-candidates`` / ``ggf-php-margin2`` / ``ggf-php-below-zero`` (the other
suppressing forms), ``ggf-php-peaks`` (the prior taken at the head's peak of each 3 x 3 window:
``peak_window=3``), ``ggf-php-motion5`` (the motion map over 5 x 5 cells), ``ggf-php-peaks-at-test``
(the ``ggf-php-previous`` checkpoint, not trained again, evaluated with ``peak_window=3``),
``ggf-php-margin{1,2,4}-at-test`` (that checkpoint evaluated with ``test_best_margin`` 1, 2
or 4 logits: cells within it of the prompt's best keep the head's score); ``ggf-php-replay`` (the
shipped ``configs/demo/*_ggf-php-replay_*``) and ``ggf-php-replay-candidates`` (it relative to
the best of the head's candidates, ``candidate_score=0.2``, trained so); ``ggf-referents`` (GGF
with the referent loss), ``hdp`` / ``mhca`` (GGF replaced by HDP / MHCA), ``text-blind``.

    python benchmarks/prompt_following.py                               # demo size: 600 frames,
                                                                        # 400 iterations
    python benchmarks/prompt_following.py --frames 3334 --iters 1000    # grounding.py's budget
    python benchmarks/prompt_following.py --frames 40 --iters 4 --val-frames 4   # smoke size
"""

from __future__ import annotations

import argparse
import json
import math
import os
import os.path as osp
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (  # noqa: E402
    SENSOR,
    machine_info,
    make_synthetic_set,
    medians,
    stack_versions,
    time_interleaved,
    work_folder,
    write_json,
)


def _previous(motion: Optional[dict] = None, **prior) -> dict:
    """PromptHeatmapPrior options of the shipped prior before this round (a 3 x 3 motion window
    without its extremes, no head loss before the prior), then ``motion`` and ``prior``: the
    variants measured against it keep it, so their kept runs rebuild."""
    # ConfigDict.update merges nested dicts: the config's other motion_map keys stay
    return dict(
        base_loss_weight=0.0,
        motion_map={**dict(kernel=3, extremes=False), **(motion or {})},
        **prior,
    )


def _ext7(motion: Optional[dict] = None, **prior) -> dict:
    """PromptHeatmapPrior options of the 3 x 3 / 7 x 7 form (window means over 3 x 3 cells,
    extremes over 7 x 7), further motion-map options ``motion`` and ``prior`` besides (a new
    dict each call)."""
    return dict(
        motion_map=dict(kernel=3, extremes=True, extremes_kernel=7, **(motion or {})), **prior
    )


#: the radar_motion_map options of the Doppler profile (spread and azimuth-profile tangential
#: speed over the means' 3 x 3 cells)
DOPPLER_PROFILE = dict(doppler_profile=True, profile_kernel=3)
#: PromptHeatmapPrior's per-cell MLP of the motion channels
MOTION_ENCODER = dict(hidden=32, features=16)
#: PromptHeatmapPrior's replay of past training steps' motion pairs
MOTION_REPLAY = dict(capacity=4096, batch=64, loss_weight=1.0)


#: lr_mult of the prior's hashed word and quantity tables (custom_keys of the optimizer)
SPARSE_TABLES_5X = {
    f'heatmap_prior.{name}': 5.0
    for name in ('words', 'word_coefficients', 'quantity_context', 'quantity_coefficients')
}
#: variant -> its shipped demo config (``config``: ggf, pgf, php or php-replay) and what
#: changes: the text fusion stage, ``FrameGroupedSampler`` batches (``grouped``), the referent
#: loss on frame distractors (``referents``: True on, False off, absent as the config has it),
#: every object of the frame a distractor (``all_distractors``: the VoD info file
#: ``write_distractor_infos`` writes into the set) and
#: PromptHeatmapPrior options (``prior``); ``checkpoint_of``: not trained, the named variant's
#: checkpoint (trained in the same run or an earlier one in ``--work-dir``) evaluated as is
VARIANTS = {
    'ggf': dict(config='ggf'),
    'ggf-referents': dict(config='ggf', referents=True),
    'pgf': dict(config='pgf'),
    'pgf-grouped': dict(config='pgf', grouped=True),
    'ggf-php': dict(config='php'),
    # the shipped replay form: the same config as ggf-php-motion3-ext7-enc-replay-place-all
    'ggf-php-replay': dict(config='php-replay'),
    # the shipped form less one of its two changes of this round
    'ggf-php-no-base-loss': dict(config='php', prior=dict(base_loss_weight=0.0)),
    'ggf-php-motion3': dict(config='php', prior=dict(motion_map=dict(kernel=3, extremes=False))),
    # means over 3 x 3 cells, extremes over 7 x 7
    'ggf-php-motion3-ext7': dict(config='php', prior=_ext7()),
    # the 3 x 3 / 7 x 7 checkpoint read out with its prior scaled (0: the head alone) or with
    # the cells within 1 logit of the prompt's best keeping the head's score
    **{
        f'ggf-php-motion3-ext7-{name}-at-test': dict(
            config='php',
            prior=_ext7(**option),
            checkpoint_of='ggf-php-motion3-ext7',
        )
        for name, option in (
            ('scale0', dict(test_scale=0.0)),
            ('scale0.5', dict(test_scale=0.5)),
            ('margin1', dict(test_best_margin=1.0)),
            ('candidates', dict(candidate_score=0.2)),
        )
    },
    # with a pairwise ranking loss of the prior's output at the referents over the distractors
    # (weight 1 or 4), and with every object of the frame the prompt leaves out as a
    # distractor (-all; the frame's other prompts name only the counterfactual partner:
    # crossing <-> stationary)
    **{
        f'ggf-php-motion3-ext7-rank{w}{"-all" if every else ""}'.replace('rank1', 'rank'): dict(
            config='php',
            prior=_ext7(rank_loss_weight=float(w)),
            **(dict(all_distractors=True) if every else {}),
        )
        for w in (1, 4)
        for every in (False, True)
    },
    # the motion term reading standardised channels (their mean and variance over the cells
    # with radar points), without and with the rank loss
    **{
        f'ggf-php-motion3-ext7{rank}-std': dict(
            config='php',
            prior=_ext7(standardize_motion=True, rank_loss_weight=weight),
        )
        for rank, weight in (('', 0.0), ('-rank', 1.0))
    },
    # a further motion term fitted in closed form: per word, the discriminant of the motion
    # channels at the training prompts' referents against their distractors
    **{
        f'ggf-php-motion3-ext7{rank}-disc': dict(
            config='php',
            prior=_ext7(
                motion_discriminant=dict(shrinkage=5.0, ridge=0.1), rank_loss_weight=weight
            ),
        )
        for rank, weight in (('', 0.0), ('-rank', 1.0))
    },
    # ... its coefficient's constant starting at 8 logits per unit of the score, not 1
    'ggf-php-motion3-ext7-disc8': dict(
        config='php',
        prior=_ext7(motion_discriminant=dict(shrinkage=5.0, ridge=0.1, scale_init=8.0)),
    ),
    # the motion term reading a per-cell MLP of the channels, the Doppler profile's two
    # channels, or both
    'ggf-php-motion3-ext7-enc': dict(config='php', prior=_ext7(motion_encoder=MOTION_ENCODER)),
    # ... its checkpoint with the prior's output scaled at test time: every margin between a
    # prompt's best cell and the others multiplied by k
    **{
        f'ggf-php-motion3-ext7-enc-scale{k}-at-test': dict(
            config='php',
            prior=_ext7(motion_encoder=MOTION_ENCODER, test_scale=float(k)),
            checkpoint_of='ggf-php-motion3-ext7-enc',
        )
        for k in ('2', '4')
    },
    # ... and the motion term also ranked on 64 replayed pairs of past training steps a step,
    # with the frame's other prompts' referents as distractors or every object it leaves out
    **{
        f'ggf-php-motion3-ext7-enc-replay{"-all" if every else ""}': dict(
            config='php',
            prior=_ext7(motion_encoder=MOTION_ENCODER, motion_replay=MOTION_REPLAY),
            **(dict(all_distractors=True) if every else {}),
        )
        for every in (False, True)
    },
    # ... the replay (frame distractors, or every object: -all) with the pairwise rank loss of
    # the prior's output beside it, which lifted side and depth on the 3 x 3 / 7 x 7 form
    **{
        f'ggf-php-motion3-ext7-rank-enc-replay{"-all" if every else ""}': dict(
            config='php',
            prior=_ext7(
                motion_encoder=MOTION_ENCODER, motion_replay=MOTION_REPLAY, rank_loss_weight=1.0
            ),
            **(dict(all_distractors=True) if every else {}),
        )
        for every in (False, True)
    },
    # ... the replay ranking the place term beside the motion term
    **{
        f'ggf-php-motion3-ext7-enc-replay-place{"-all" if every else ""}': dict(
            config='php',
            prior=_ext7(
                motion_encoder=MOTION_ENCODER, motion_replay={**MOTION_REPLAY, 'place': True}
            ),
            **(dict(all_distractors=True) if every else {}),
        )
        for every in (False, True)
    },
    # ... with place, every object a distractor, the replay's loss at weight 2
    'ggf-php-motion3-ext7-enc-replay2-place-all': dict(
        config='php-replay',
        prior=dict(motion_replay=dict(loss_weight=2.0)),
    ),
    # ... the shipped replay config relative to the best of the head's candidates (cells it
    # scores at least 0.2), trained so: each prompt's best detection keeps the head's score
    'ggf-php-replay-candidates': dict(config='php-replay', prior=dict(candidate_score=0.2)),
    # ... with place, every object a distractor, and the rank loss beside it
    'ggf-php-motion3-ext7-rank-enc-replay-place-all': dict(
        config='php',
        prior=_ext7(
            motion_encoder=MOTION_ENCODER,
            motion_replay={**MOTION_REPLAY, 'place': True},
            rank_loss_weight=1.0,
        ),
        all_distractors=True,
    ),
    'ggf-php-motion3-ext7-prof': dict(config='php', prior=_ext7(DOPPLER_PROFILE)),
    'ggf-php-motion3-ext7-prof-enc': dict(
        config='php', prior=_ext7(DOPPLER_PROFILE, motion_encoder=MOTION_ENCODER)
    ),
    # ... and the motion coefficients (and the words' own rows) at 5x the prior's 5x
    'ggf-php-motion3-ext7-rank-all-motion-lr5': dict(
        config='php',
        prior=_ext7(rank_loss_weight=1.0),
        all_distractors=True,
        lr_mults={f'heatmap_prior.{n}': 25.0 for n in ('w_motion', 'word_coefficients')},
    ),
    # the sum's losses train the prior only; the head learns from its loss before the prior
    'ggf-php-motion3-ext7-detach': dict(
        config='php',
        prior=_ext7(detach_head=True),
    ),
    **{
        f'ggf-php-motion3-ext7-detach-scale{k}-at-test': dict(
            config='php',
            prior=_ext7(detach_head=True, test_scale=float(k)),
            checkpoint_of='ggf-php-motion3-ext7-detach',
        )
        for k in ('0', '0.5')
    },
    # a gate log σ(z) on the head's heatmap, z trained at the referents and distractors
    # (at the shipped prior's 5x learning rate its logits swung by 5 between steps)
    'ggf-php-gate': dict(
        config='php', prior=dict(suppress='gate', gate_loss_weight=1.0), prior_lr_mult=1.0
    ),
    # the gate's loss also at the head's answers that no referent explains
    'ggf-php-gate-negatives': dict(
        config='php',
        prior=dict(suppress='gate', gate_loss_weight=1.0, gate_negative_score=0.1),
        prior_lr_mult=1.0,
    ),
    # the gate's loss also at every cell, weighted by the head's probability there
    'ggf-php-gate-answers': dict(
        config='php',
        prior=dict(suppress='gate', gate_loss_weight=1.0, gate_answer_weight=1.0),
        prior_lr_mult=1.0,
    ),
    'ggf-php-gate-answers-lr2.5': dict(
        config='php',
        prior=dict(suppress='gate', gate_loss_weight=1.0, gate_answer_weight=1.0),
        prior_lr_mult=2.5,
    ),
    **{
        f'ggf-php-gate-answers-power{k}-at-test': dict(
            config='php',
            prior=dict(
                suppress='gate', gate_loss_weight=1.0, gate_answer_weight=1.0, gate_power=float(k)
            ),
            prior_lr_mult=1.0,
            checkpoint_of='ggf-php-gate-answers',
        )
        for k in (2, 4)
    },
    # the gate at 1x, its sparse tables (word and quantity rows: each learns only from the
    # prompts holding its word) at the shipped prior's 5x
    'ggf-php-gate-tables5': dict(
        config='php',
        prior=dict(suppress='gate', gate_loss_weight=1.0),
        prior_lr_mult=1.0,
        lr_mults=SPARSE_TABLES_5X,
    ),
    'ggf-php-gate-lr2.5': dict(
        config='php', prior=dict(suppress='gate', gate_loss_weight=1.0), prior_lr_mult=2.5
    ),
    **{
        f'ggf-php-gate-power{k}-at-test': dict(
            config='php',
            prior=dict(suppress='gate', gate_loss_weight=1.0, gate_power=float(k)),
            prior_lr_mult=1.0,
            checkpoint_of='ggf-php-gate',
        )
        for k in (2, 4)
    },
    # the previous shipped form and the variants measured against it
    'ggf-php-previous': dict(config='php', prior=_previous()),
    'ggf-php-no-referents': dict(config='php', prior=_previous(), referents=False),
    'ggf-php-additive': dict(config='php', prior=_previous(suppress=None, loss_weight=1.0)),
    'ggf-php-candidates': dict(config='php', prior=_previous(candidate_score=0.2)),
    'ggf-php-margin2': dict(config='php', prior=_previous(best_margin=2.0)),
    'ggf-php-below-zero': dict(config='php', prior=_previous(suppress='below-zero')),
    'ggf-php-peaks': dict(config='php', prior=_previous(peak_window=3)),
    'ggf-php-motion5': dict(config='php', prior=_previous(dict(kernel=5))),
    'ggf-php-peaks-at-test': dict(
        config='php', prior=_previous(peak_window=3), checkpoint_of='ggf-php-previous'
    ),
    **{
        f'ggf-php-margin{m}-at-test': dict(
            config='php',
            prior=_previous(test_best_margin=float(m)),
            checkpoint_of='ggf-php-previous',
        )
        for m in (1, 2, 4)
    },
    'hdp': dict(config='ggf', stage=dict(type='HadamardFusion')),
    'mhca': dict(config='ggf', stage=dict(type='CrossAttentionFusion', num_heads=8)),
    'text-blind': dict(config='ggf', stage='text-blind'),
}
HEADLINE = ('EAA/mAP_3d_R11', 'DCA/mAP_3d_R11')
METRIC_PREFIX = 'Talk2Radar/'


def variant_config(name: str, data_root: str, work_dir: str, iters: int, seed: int, val_samples):
    """The demo config of a variant, trained for ``iters`` iterations."""
    from t2r_plugin.config_files import (
        DEMO_CONFIG,
        PGF_DEMO_CONFIG,
        PHP_DEMO_CONFIG,
        PHP_REPLAY_DEMO_CONFIG,
    )
    from t2r_plugin.datasets.synthetic.object_infos import OBJECT_INFOS
    from t2r_plugin.demo import demo_config

    spec = VARIANTS[name]
    stage = spec.get('stage')
    cfg = demo_config(
        data_root,
        work_dir,
        iters,
        with_text=stage != 'text-blind',
        seed=seed,
        val_samples=val_samples,
        config={
            'ggf': DEMO_CONFIG,
            'pgf': PGF_DEMO_CONFIG,
            'php': PHP_DEMO_CONFIG,
            'php-replay': PHP_REPLAY_DEMO_CONFIG,
        }[spec['config']],
    )
    if isinstance(stage, dict):
        cfg.model.fusion.stage = dict(stage)
    if spec.get('grouped'):
        cfg.train_dataloader.sampler = dict(type='FrameGroupedSampler', shuffle=True)
    if 'prior' in spec:
        cfg.model.heatmap_prior.update(spec['prior'])
    if 'prior_lr_mult' in spec:
        cfg.optim_wrapper.paramwise_cfg = dict(
            custom_keys={'heatmap_prior': dict(lr_mult=spec['prior_lr_mult'])}
        )
    for key, mult in spec.get('lr_mults', {}).items():  # longer keys win (mmengine)
        cfg.optim_wrapper.paramwise_cfg.custom_keys[key] = dict(lr_mult=mult)
    if 'referents' in spec:
        cfg.train_dataloader.dataset.frame_distractors = spec['referents']
        cfg.model.referent_loss = dict(loss_weight=1.0) if spec['referents'] else None
    if spec.get('all_distractors'):  # every object of the frame the prompt leaves out
        cfg.train_dataloader.dataset.frame_distractors = OBJECT_INFOS
    if isinstance(cfg.train_dataloader.dataset.get('frame_distractors'), str):
        object_infos(cfg, data_root, seed)
    cfg.default_hooks.visualization = dict(type='Det3DVisualizationHook', draw=False)
    return cfg


def object_infos(cfg, data_root: str, seed: int) -> str:
    """The VoD info file of every object of the synthetic set's training frames that ``cfg``
    names as ``frame_distractors``, written once (``write_distractor_infos``)."""
    from t2r_plugin.demo import write_distractor_infos

    path = osp.join(data_root, cfg.train_dataloader.dataset.frame_distractors)
    if osp.isfile(path):
        return osp.abspath(path)
    return write_distractor_infos(cfg, data_root, seed)


def validate(cfg, checkpoint: str) -> Dict[str, float]:
    """The val split's metrics of ``checkpoint`` under ``cfg`` (mmengine's ``Runner.val``)."""
    from mmengine.registry import RUNNERS

    cfg = cfg.copy()
    cfg.load_from = checkpoint
    return {k: float(v) for k, v in RUNNERS.build(cfg).val().items()}


def time_variants(cfgs: Dict[str, object], data_root: str, reps: int) -> Dict[str, Dict]:
    """Training-step and 8-prompt inference seconds of every trained variant, in turns."""
    import torch
    from mmengine.registry import init_default_scope

    from common import build_split, collate
    from t2r_plugin.apis import Talk2RadarInferencer

    init_default_scope('mmdet3d')
    any_cfg = next(iter(cfgs.values()))[0]
    train_set = build_split(any_cfg, data_root, 'train', 'train_dataloader')
    batch = collate(train_set, [0, 1, 2, 3])
    val_dir = osp.join(data_root, SENSOR, 'ImageSets', 'val.txt')
    with open(val_dir) as f:
        fid = f.readline().strip()
    points = osp.join(data_root, SENSOR, 'training', 'velodyne', f'{fid}.bin')
    prompts = [
        'the car on the left',
        'the cars on the right',
        'the pedestrian approaching us',
        'the cyclists moving away from us',
        'the car between 5 and 15 m away',
        'the cars farther than 25 m',
        'all the pedestrians',
        'the cyclist crossing the road',
    ]
    train_calls, infer_calls = {}, {}
    for name, (cfg, ckpt) in cfgs.items():
        inferencer = Talk2RadarInferencer(cfg, ckpt)
        model = inferencer.model
        data = dict(batch)

        def step(model=model, data=data):
            model.train()
            batch_data = model.data_preprocessor(data, True)
            losses = model.loss(batch_data['inputs'], batch_data['data_samples'])
            total = sum(v.sum() for k, v in losses.items() if 'loss' in k)
            total.backward()
            model.zero_grad(set_to_none=True)
            model.eval()

        def infer(inferencer=inferencer):
            with torch.no_grad():
                inferencer(points, prompts)

        train_calls[name] = step
        infer_calls[name] = infer
    train = medians(time_interleaved(train_calls, 'cpu', reps))
    infer = medians(time_interleaved(infer_calls, 'cpu', reps))
    return {n: dict(train_step_s=train[n], infer_8_prompts_s=infer[n]) for n in cfgs}


def main(argv: Optional[List[str]] = None) -> Dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--frames', type=int, default=600, help='synthetic frames (60 %% train)')
    parser.add_argument('--iters', type=int, default=400, help='training iterations, batch 4')
    parser.add_argument(
        '--variants',
        nargs='+',
        default=['ggf', 'ggf-php'],
        choices=list(VARIANTS),
        help='models',
    )
    parser.add_argument(
        '--prompt-sampling',
        choices=('random', 'contrastive'),
        default='contrastive',
        help="the synthetic set's prompts (t2r synth --prompt-sampling): contrastive (every "
        'constraint excludes an object of the class, counterfactuals in the same frame) or '
        'random (most prompts answered by the class alone)',
    )
    parser.add_argument(
        '--val-frames',
        type=int,
        default=None,
        help='counterfactual pairs on the first N val frames',
    )
    parser.add_argument(
        '--val-samples', type=int, default=None, help='mAP on the first N val prompts only'
    )
    parser.add_argument('--reps', type=int, default=5, help='timing rounds')
    parser.add_argument('--seed', type=int, default=0, help='data and model seed')
    parser.add_argument('--work-dir', default=None, help='keep data and checkpoints here')
    parser.add_argument(
        '--reuse',
        action='store_true',
        help='with --work-dir: evaluate the checkpoints (and mAP) of an earlier run there',
    )
    parser.add_argument('--out', type=Path, default=None, help='results folder')
    parser.add_argument(
        '--name', default=None, help='JSON name (default prompt_following_<frames>f_<iters>it)'
    )
    args = parser.parse_args(argv)
    os.environ['CUDA_VISIBLE_DEVICES'] = ''  # CPU figures (the timings compare on one device)
    from t2r_plugin.demo import train_and_evaluate
    from t2r_plugin.evaluation.functional.prompt_following import (
        ATTRIBUTES,
        WORDINGS,
        evaluate_prompt_following,
        format_answer_counts,
        format_answer_shares,
        format_contrasts,
        format_pair_contrasts,
    )
    from t2r_plugin.io.outputs import atomic_write_json

    start = time.time()
    work, tmp = work_folder(args.work_dir)
    data_root = osp.join(work, 'data')
    t0 = time.time()
    summary = make_synthetic_set(
        data_root, args.frames, seed=args.seed, prompt_sampling=args.prompt_sampling
    )
    data_seconds = time.time() - t0
    print(
        f'[prompt-following] {args.frames} frames ({summary["splits"]}), '
        f'{summary["prompts"]} prompts in {data_seconds:.0f} s',
        flush=True,
    )
    figures: Dict[str, Dict] = {}
    following: Dict[str, Dict] = {}
    seconds: Dict[str, float] = {}
    trained: Dict[str, tuple] = {}
    for name in args.variants:
        t0 = time.time()
        work_dir = osp.join(work, name)
        cfg = variant_config(name, data_root, work_dir, args.iters, args.seed, args.val_samples)
        ckpt = osp.join(work_dir, f'iter_{args.iters}.pth')
        saved = osp.join(work_dir, 'val_metrics.json')
        source = VARIANTS[name].get('checkpoint_of')
        if source is not None:
            ckpt = osp.join(work, source, f'iter_{args.iters}.pth')
            if not osp.isfile(ckpt):
                parser.error(f'{name} evaluates the checkpoint of {source}: {ckpt} is missing')
            print(f'[prompt-following] {name}: validating {ckpt}', flush=True)
            metrics = validate(cfg, ckpt)
            os.makedirs(work_dir, exist_ok=True)
            atomic_write_json(saved, metrics)
        elif args.reuse and osp.isfile(ckpt) and osp.isfile(saved):
            print(f'[prompt-following] {name}: reusing {ckpt}', flush=True)
            with open(saved) as f:
                metrics = json.load(f)
        else:
            print(f'[prompt-following] training {name} for {args.iters} iterations', flush=True)
            metrics = train_and_evaluate(cfg)
            atomic_write_json(saved, metrics)
        figures[name] = {
            k[len(METRIC_PREFIX) :] if k.startswith(METRIC_PREFIX) else k: v
            for k, v in metrics.items()
        }
        trained[name] = (cfg, ckpt)
        res = evaluate_prompt_following(
            cfg,
            ckpt,
            data_root,
            args.seed,
            SENSOR,
            max_frames=args.val_frames,
            prompt_sampling=args.prompt_sampling,
        )
        following[name] = res
        seconds[name] = time.time() - t0
        print(
            f'[prompt-following] {name}: {res["prompts"]} counterfactual prompts on '
            f'{res["frames"]} frames, {seconds[name]:.0f} s',
            flush=True,
        )
        for wording in WORDINGS:
            print('\n'.join(format_contrasts({name: res['summary']}, wording)), flush=True)
        print('\n'.join(format_answer_counts({name: res['summary']})), flush=True)
        print('\n'.join(format_answer_shares({name: res['summary']})), flush=True)
    print('[prompt-following] timing the trained models in turns', flush=True)
    cost = time_variants(trained, data_root, args.reps)
    if tmp is not None:
        tmp.cleanup()

    summaries = {n: r['summary'] for n, r in following.items()}
    print(
        f'\nCounterfactual prompt following, {args.frames} frames, {args.iters} iterations x '
        f'batch 4, {following[args.variants[0]]["frames"]} val frames (contrast: 0 text-blind, '
        '1 perfect; AP: referent-level, BEV centre within 2 m)'
    )
    for wording in WORDINGS:
        print('\n'.join(format_contrasts(summaries, wording)))
        print()
    print('\n'.join(format_answer_counts(summaries)))
    print()
    print('\n'.join(format_answer_shares(summaries)))
    print()
    print('\n'.join(format_pair_contrasts(summaries)))
    print()
    col = max(14, *(len(n) + 2 for n in args.variants))
    print(f'{"":<26}' + ''.join(f'{n:>{col}}' for n in args.variants))
    for key in HEADLINE:
        print(f'{key:<26}' + ''.join(f'{figures[n].get(key, math.nan):>{col}.2f}' for n in figures))
    for key, label in (
        ('train_step_s', 'train step (s, batch 4)'),
        ('infer_8_prompts_s', 'infer 8 prompts (s)'),
    ):
        print(f'{label:<26}' + ''.join(f'{cost[n][key]:>{col}.3f}' for n in args.variants))
    base = 'ggf' if 'ggf' in cost else None
    if base:
        for key, label in (
            ('train_step_s', 'train step / GGF'),
            ('infer_8_prompts_s', 'inference / GGF'),
        ):
            print(
                f'{label:<26}'
                + ''.join(f'{cost[n][key] / cost[base][key]:>{col}.2f}' for n in args.variants)
            )
    total = time.time() - start
    print(
        f'total {total:.0f} s (data {data_seconds:.0f} s; '
        + ', '.join(f'{n} {s:.0f} s' for n, s in seconds.items())
        + ')'
    )
    result = dict(
        benchmark='prompt_following',
        machine=machine_info('cpu'),
        versions=stack_versions(),
        settings=dict(
            frames=args.frames,
            iters=args.iters,
            batch=4,
            seed=args.seed,
            prompt_sampling=args.prompt_sampling,
            val_frames=args.val_frames,
            val_samples=args.val_samples,
            variants=args.variants,
            attributes=list(ATTRIBUTES),
            timing_reps=args.reps,
        ),
        data=summary,
        map=figures,
        prompt_following=summaries,
        counterfactual_prompts={n: r['prompts'] for n, r in following.items()},
        cost=cost,
        seconds=dict(total=total, data=data_seconds, per_variant=seconds),
    )
    path = write_json(
        args.name or f'prompt_following_{args.frames}f_{args.iters}it', result, args.out
    )
    print(f'wrote {path}')
    return result


if __name__ == '__main__':
    main()
