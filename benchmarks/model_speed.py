"""Speed of T-RadarNet at the paper's grid, and the cost of its text conditioning.

Builds the paper's Radar5 model (`PAPER_CONFIG`: 320 x 320 pillars, SECOND 64/128/256,
GGF on all stages, Deformable FPN, CenterPoint head with DCN separable head; the offline MiniLM
text encoder, as ALBERT weights cannot be downloaded here) and the same
detector without text (``t2r_plugin.demo.text_blind``: same parts and weights, no text
encoder, no fusion). Inputs are real frames of a small synthetic set written to a temporary
folder and loaded through the config's own pipelines. Timed in turns, median of
``--infer-reps`` / ``--reps`` rounds (ratios: the median of the per-round ratios):

* inference latency, batch 1 (``model.test_step``: voxelization .. NMS);
* training step, batch 4 (``model.train_step`` with AdamW: forward, loss, backward, update);

each for three variants:

* ``t-radarnet``: the full model (prompt encoder + GGF);
* ``t-radarnet, text cached``: the same model with the batch's prompt features computed
  once beforehand, so the difference to the text-blind model is GGF only;
* ``text-blind``: the stock CenterPoint with the same weights;

and with ``--multi-sensor`` a fourth, timed in the same turns:

* ``lidar + radar5, text-routed``: the paper-grid LiDAR + Radar5 T-RadarNet
  (`MULTI_SENSOR_CONFIG`: the same model with a LiDAR pillar branch and the text-routed
  sensor fusion) on the same frames and prompts with both clouds, its ratio against
  ``t-radarnet`` (the single-sensor model).

Ratios are against ``text-blind`` measured in the same run. Targets for the GGF-only ratio:
training step <= 1.15x, inference <= 1.10x.

    python benchmarks/model_speed.py [--device cpu|cuda] [--reps 5] [--skip-train] [--multi-sensor]
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Dict, List, Optional

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (  # noqa: E402
    HEAD_DCN_CHOICES,
    HEAD_DCN_HELP,
    MULTI_SENSOR_INFOS,
    ROOT,
    apply_head_dcn,
    build_split,
    collate,
    default_device,
    machine_info,
    make_synthetic_set,
    medians,
    stack_versions,
    time_interleaved,
    write_json,
)

PAPER_CONFIG = (
    'projects/T-RadarNet/configs/'
    't-radarnet_pillar016_second_dfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py'
)
MULTI_SENSOR_CONFIG = (
    'projects/T-RadarNet/configs/multi_sensor/'
    't-radarnet_pillar016_second_dfpn_ggf_minilm_text-routed_4xb4-cosine-80e_'
    'talk2radar-lidar-radar5.py'
)
#: GGF-only ratio (text cached / text-blind) targets per task.
TARGET_GGF_RATIO = {'training step': 1.15, 'inference': 1.10}
VARIANTS = ('t-radarnet', 't-radarnet, text cached', 'text-blind')
MULTI_SENSOR = 'lidar + radar5, text-routed'


def build_model(config: str, device: str, head_dcn: str = 'auto'):
    """``(cfg, model)``: a config's model built with seed 0 and initialised, on CPU."""
    from mmdet3d.registry import MODELS
    from mmengine.config import Config
    from mmengine.registry import init_default_scope

    import t2r_plugin  # noqa: F401  (registers the plugin)

    cfg = Config.fromfile(str(ROOT / config))
    cfg.head_dcn = apply_head_dcn(cfg.model, head_dcn, device)
    init_default_scope('mmdet3d')
    torch.manual_seed(0)
    model = MODELS.build(copy.deepcopy(cfg.model))
    model.init_weights()
    return cfg, model


def build_models(config: str, device: str, head_dcn: str = 'auto'):
    """The text-conditioned model and its text-blind twin with the same weights."""
    from mmdet3d.registry import MODELS

    from t2r_plugin.demo import text_blind

    cfg, text_model = build_model(config, device, head_dcn)
    blind_model = MODELS.build(text_blind(cfg.model))
    missing, unexpected = blind_model.load_state_dict(text_model.state_dict(), strict=False)
    if missing:
        raise RuntimeError(f'text-blind twin has parameters the text model lacks: {missing}')
    assert all(k.startswith(('text_encoder.', 'text_fusion.')) for k in unexpected), unexpected
    return cfg, text_model.to(device), blind_model.to(device)


def encode(model, prompts: List[str]):
    """Prompt features of ``prompts`` (the frozen encoder's output, computed once)."""
    with torch.no_grad():
        return model.text_encoder(prompts)


@contextlib.contextmanager
def cached_text(model, prompts: List[str], feats):
    """Make ``model.text_encoder`` return ``feats`` (computed for ``prompts``) while active."""
    encoder = model.text_encoder

    def forward(batch_prompts):
        if list(batch_prompts) != list(prompts):
            raise RuntimeError('cached_text: the model was called with other prompts')
        return feats

    encoder.forward = forward
    try:
        yield feats
    finally:
        del encoder.forward  # back to the class's forward


def variant_calls(text_model, blind_model, prompts: List[str], run) -> Dict[str, object]:
    """One closure per variant; ``run(model)`` does the timed work."""
    feats = encode(text_model, prompts)

    def cached():
        with cached_text(text_model, prompts, feats):
            run(text_model)

    return {
        't-radarnet': lambda: run(text_model),
        't-radarnet, text cached': cached,
        'text-blind': lambda: run(blind_model),
    }


def build_multi_sensor_model(device: str, head_dcn: str = 'auto'):
    """The paper-grid LiDAR + Radar5 text-routed model (`MULTI_SENSOR_CONFIG`)."""
    cfg, model = build_model(MULTI_SENSOR_CONFIG, device, head_dcn)
    return cfg, model.to(device)


def paired_ratio(times: Dict[str, List[float]], name: str, baseline: str) -> float:
    """Median over the rounds of ``name``'s time over ``baseline``'s in the same round.

    The variants run in turns, so a round's two times share the machine's state; the ratio per
    round cancels a load that drifts between rounds, which a ratio of medians does not.
    """
    return statistics.median(a / b for a, b in zip(times[name], times[baseline], strict=True))


def task_rows(task: str, batch: int, times: Dict[str, List[float]]) -> List[dict]:
    """One row per variant: median seconds, paired ratio to ``text-blind`` (and the
    multi-sensor model's to the single-sensor ``t-radarnet``)."""
    med = medians(times)
    rows = []
    for name in times:
        row = dict(
            task=task,
            batch=batch,
            variant=name,
            seconds=med[name],
            ratio_vs_text_blind=paired_ratio(times, name, 'text-blind'),
            times_s=times[name],
        )
        if name == MULTI_SENSOR:
            row['ratio_vs_single_sensor'] = paired_ratio(times, name, 't-radarnet')
        rows.append(row)
    return rows


def captured_fusion_inputs(model, run) -> tuple:
    """The ``(feats, text)`` that ``model.text_fusion`` receives while ``run()`` runs once."""
    seen = []
    handle = model.text_fusion.register_forward_pre_hook(
        lambda module, args: seen.append(([f.detach().clone() for f in args[0]], args[1]))
    )
    try:
        run()
    finally:
        handle.remove()
    return seen[0]


def fusion_alone_seconds(model, feats, text, train: bool, device: str, reps: int) -> float:
    """Median seconds of the text fusion alone on captured inputs: forward (inference), or
    forward and backward into its parameters and inputs (training)."""
    fusion = model.text_fusion

    def call():
        if not train:
            with torch.no_grad():
                fusion(feats, text)
            return
        inputs = [f.requires_grad_(True) for f in feats]
        out = fusion(inputs, text)
        torch.autograd.backward([o.sum() for o in out])
        fusion.zero_grad(set_to_none=True)
        for f in inputs:
            f.grad = None

    return medians(time_interleaved({'fusion': call}, device, reps))['fusion']


def count_params(model) -> int:
    return sum(p.numel() for p in model.parameters())


def main(argv: Optional[List[str]] = None) -> Dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--device', default=default_device())
    parser.add_argument('--reps', type=int, default=5, help='rounds of training steps')
    parser.add_argument(
        '--infer-reps',
        type=int,
        default=20,
        help='rounds of inference (a fraction of a training step each; its run-to-run spread '
        'on a shared CPU is larger than the text overhead, so it takes more rounds)',
    )
    parser.add_argument('--config', default=PAPER_CONFIG)
    parser.add_argument('--train-batch', type=int, default=4)
    parser.add_argument('--skip-train', action='store_true')
    parser.add_argument(
        '--multi-sensor',
        action='store_true',
        help='also time the LiDAR + Radar5 text-routed model against the radar-only one',
    )
    parser.add_argument('--head-dcn', default='auto', choices=HEAD_DCN_CHOICES, help=HEAD_DCN_HELP)
    parser.add_argument('--out', type=Path, default=None, help='results folder')
    args = parser.parse_args(argv)
    device = args.device

    from mmengine.optim import OptimWrapper

    cfg, text_model, blind_model = build_models(args.config, device, args.head_dcn)
    multi = None
    if args.multi_sensor:
        multi_cfg, multi_model = build_multi_sensor_model(device, args.head_dcn)
    with tempfile.TemporaryDirectory() as root:
        make_synthetic_set(root, frames=24, seed=0, lidar=args.multi_sensor)
        val = build_split(cfg, root, 'val', 'test_dataloader')
        train = build_split(cfg, root, 'train', 'train_dataloader')
        train_ids = list(range(min(args.train_batch, len(train))))
        infer_batch = collate(val, [0])
        train_batch = collate(train, train_ids)
        if args.multi_sensor:
            # the same samples (frame, prompt) with both clouds, in the LiDAR frame
            multi = dict(
                inference=collate(
                    build_split(multi_cfg, root, 'val', 'test_dataloader', MULTI_SENSOR_INFOS),
                    [0],
                ),
                train=collate(
                    build_split(multi_cfg, root, 'train', 'train_dataloader', MULTI_SENSOR_INFOS),
                    train_ids,
                ),
            )
            for key, batch in (('inference', infer_batch), ('train', train_batch)):
                # (the prompts may differ: the prompt-aware flip draws its own coin)
                same = [s.metainfo['sample_idx'] for s in multi[key]['data_samples']] == [
                    s.metainfo['sample_idx'] for s in batch['data_samples']
                ]
                if not same:
                    raise RuntimeError(f'multi-sensor {key} batch: not the same samples')
    # Points are loaded into memory by the pipeline; the folder is no longer needed.
    infer_prompts = [s.metainfo['prompt'] for s in infer_batch['data_samples']]
    train_prompts = [s.metainfo['prompt'] for s in train_batch['data_samples']]
    num_points = int(infer_batch['inputs']['points'][0].shape[0])

    rows = []
    # ---------------------------------------------------------------- inference, batch 1
    text_model.eval()
    blind_model.eval()

    def infer(model):
        with torch.no_grad():
            model.test_step(copy.copy(infer_batch))

    calls = variant_calls(text_model, blind_model, infer_prompts, infer)
    if multi is not None:
        multi_model.eval()

        def infer_multi():
            with torch.no_grad():
                multi_model.test_step(copy.copy(multi['inference']))

        calls[MULTI_SENSOR] = infer_multi
    times = time_interleaved(calls, device, args.infer_reps)
    rows += task_rows('inference', 1, times)
    feats, text = captured_fusion_inputs(text_model, lambda: infer(text_model))
    alone = dict(inference=fusion_alone_seconds(text_model, feats, text, False, device, 20))
    print(
        '.. inference, batch 1: '
        + ', '.join(f'{n} {s * 1e3:.0f} ms' for n, s in medians(times).items()),
        flush=True,
    )

    # ---------------------------------------------------------------- training, batch 4
    if not args.skip_train:
        text_model.train()
        blind_model.train()
        models = [text_model, blind_model] + ([multi_model] if multi is not None else [])
        wrappers = {
            id(m): OptimWrapper(
                torch.optim.AdamW(
                    [p for p in m.parameters() if p.requires_grad], lr=1e-4, weight_decay=5e-4
                )
            )
            for m in models
        }

        def step(model, batch=train_batch):
            model.train_step(copy.copy(batch), wrappers[id(model)])

        calls = variant_calls(text_model, blind_model, train_prompts, step)
        if multi is not None:
            multi_model.train()
            calls[MULTI_SENSOR] = lambda: step(multi_model, multi['train'])
        times = time_interleaved(calls, device, args.reps)
        rows += task_rows('training step', len(train_prompts), times)
        with cached_text(text_model, train_prompts, encode(text_model, train_prompts)):
            feats, text = captured_fusion_inputs(text_model, lambda: step(text_model))
        alone['training step'] = fusion_alone_seconds(text_model, feats, text, True, device, 5)

    header = f'{"task":<15}{"B":>3} {"variant":<30}{"ms":>10}{"x text-blind":>14}'
    print(
        f'\nT-RadarNet at the paper grid (320x320 pillars), device {device}, median of '
        f'{args.infer_reps} inference / {args.reps} training rounds (ratios: median of the '
        f'per-round ratios); frame of {num_points} points; head deformable conv {cfg.head_dcn}\n'
        f'{header}\n' + '-' * len(header)
    )
    for r in rows:
        extra = (
            f'  ({r["ratio_vs_single_sensor"]:.2f}x t-radarnet)'
            if 'ratio_vs_single_sensor' in r
            else ''
        )
        print(
            f'{r["task"]:<15}{r["batch"]:>3} {r["variant"]:<30}{r["seconds"] * 1e3:>10.1f}'
            f'{r["ratio_vs_text_blind"]:>13.2f}x{extra}'
        )
    ggf = {
        r['task']: r['ratio_vs_text_blind']
        for r in rows
        if r['variant'] == 't-radarnet, text cached'
    }
    verdicts = {task: ratio <= TARGET_GGF_RATIO[task] for task, ratio in ggf.items()}
    for task, ratio in ggf.items():
        print(
            ('PASS' if verdicts[task] else 'FAIL')
            + f' GGF-only overhead (text cached / text-blind), {task}: {ratio:.2f}x'
            + f' (target <= {TARGET_GGF_RATIO[task]}x)'
        )
    ok = all(verdicts.values())
    # The text fusion timed alone on the inputs it got in those steps: a second estimate of
    # GGF's share, free of the whole model's run-to-run spread.
    blind = {r['task']: r['seconds'] for r in rows if r['variant'] == 'text-blind'}
    fusion_alone = {
        task: dict(seconds=sec, ratio_estimate=(blind[task] + sec) / blind[task])
        for task, sec in alone.items()
    }
    for task, est in fusion_alone.items():
        print(
            f'   text fusion alone, {task}: {est["seconds"] * 1e3:.1f} ms '
            f'(text-blind + fusion: {est["ratio_estimate"]:.3f}x)'
        )

    result = dict(
        benchmark='model_speed',
        config=args.config,
        reps=args.reps,
        infer_reps=args.infer_reps,
        head_dcn=cfg.head_dcn,
        machine=machine_info(device),
        versions=stack_versions(),
        params=dict(
            text_model=count_params(text_model),
            text_encoder=count_params(text_model.text_encoder),
            text_fusion=count_params(text_model.text_fusion),
            text_blind=count_params(blind_model),
        ),
        frame_points=num_points,
        rows=rows,
        ggf_only_ratio=ggf,
        target_ggf_only_ratio=TARGET_GGF_RATIO,
        passed=ok,
        passed_per_task=verdicts,
        fusion_alone=fusion_alone,
        multi_sensor_config=MULTI_SENSOR_CONFIG if multi is not None else None,
    )
    path = write_json(f'model_speed-{device.split(":")[0]}', result, args.out)
    print(f'wrote {path}')
    return result


if __name__ == '__main__':
    main()
