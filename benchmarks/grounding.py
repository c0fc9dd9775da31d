"""Grounding quality: T-RadarNet against the same detector without text, and GGF vs HDP vs MHCA.

Writes a synthetic Talk2Radar set (``t2r synth`` + ``t2r create-data``; 60 / 15 / 25 % train /
val / test frames, ``--prompts-per-frame`` prompts each, so the default 3,334 frames give
2,000 training frames), then trains, for the same budget (``--iters`` iterations, batch 4,
same seed, same data order), with mmengine's Runner:

* ``t-radarnet``: the demo-size T-RadarNet (``t2r_plugin.config_files.DEMO_CONFIG``: the
  paper's architecture, 0.32 m pillars, 32/64/128 channels) with GGF on every stage;
* ``text-blind``: the same detector without text (``t2r_plugin.demo.text_blind``);
* ``no-text``: that text-blind detector trained on every object instead of the referents:
  ``VoDDataset`` on the VoD layout of the same scenes (``t2r synth --no-prompts``,
  ``t2r create-data --no-prompts``), the prompt-aware augmentations replaced by mmdet3d's own
  (the detection floor of the benchmark, as ``configs/vod/*_no-text_*`` is for the real data);
* ``hdp`` / ``mhca``: T-RadarNet with the fusion replaced by Hadamard product /
  multi-head cross-attention (the paper's ablation, as in projects/T-RadarNet/configs/ablation);
* ``pgf``: T-RadarNet with Place-Gated Fusion (``t2r_plugin.demo.PGF_DEMO_CONFIG``: the fusion
  and the frame-grouped sampler of that config; ``benchmarks/prompt_following.py`` measures
  whether the answers follow the prompt's place, depth and motion);
* the sensors (issue 21), written with the LiDAR folder of the same scenes and its infos
  (``t2r create-data --sensor lidar`` and ``--sensors radar_5frames,lidar``; boxes in the
  LiDAR frame): ``lidar`` (T-RadarNet on the LiDAR, x, y, z, reflectance, N = 32 per pillar),
  ``early-fusion`` (one flagged cloud of both, 10 features, into the stock branch),
  ``concat`` and ``text-routed`` (a LiDAR pillar branch on the same grid merged with the
  radar's by ``ConcatConvSensorFusion`` / ``TextRoutedSensorFusion``, 10 % sensor dropout;
  ``text-routed-floor``: the routing with ``min_weight=0.2``),
  the demo-size counterparts of ``projects/T-RadarNet/configs/multi_sensor/``; ``t-radarnet``
  is the radar-only row. Each two-sensor model is validated again on the same prompts with
  the LiDAR's and then the radar's points removed (columns ``NAME/no-lidar``,
  ``NAME/no-radar``).

Each model is evaluated with ``Talk2RadarMetric`` on the held-out validation prompts (frames
the models never saw): EAA and DCA 3D mAP (11 recall points), per prompt type (motion / depth /
velocity) and per depth bin. A text-blind detector cannot tell which objects a prompt means,
so it must lose to a grounded one on the referent-only ground truth. ``--reps`` repeats every
training with another seed (figures: median over seeds).

``--augment-effect`` instead trains T-RadarNet twice, with the paper configs' augmentation
(the prompt-aware horizontal flip only, as the authors train) and with the opt-in prompt-aware
global rotation / scaling added after it (the dataset base's pipeline, the ``_rotscale_``
config), and prints both and the difference (``flip+rotscale`` minus ``flip``).

    python benchmarks/grounding.py [--frames 3334] [--iters 1000] [--variants ...]
    python benchmarks/grounding.py --augment-effect [--frames 3334] [--iters 1000]
    python benchmarks/grounding.py --variants t-radarnet lidar early-fusion concat text-routed
    python benchmarks/grounding.py --frames 60 --iters 20 --val-samples 24   # smoke size
"""

from __future__ import annotations

import argparse
import os
import os.path as osp
import statistics
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (  # noqa: E402
    LIDAR,
    MULTI_SENSOR_INFOS,
    SENSOR,
    default_device,
    machine_info,
    make_synthetic_set,
    stack_versions,
    work_folder,
    write_json,
)

#: Fusion of each text-conditioned variant (None: the text-blind twin).
FUSIONS = {
    't-radarnet': 'ggf',
    'text-blind': None,
    'no-text': None,  # text-blind, trained on every object of the VoD layout (`vod_training`)
    'hdp': dict(type='HadamardFusion'),
    'mhca': dict(type='CrossAttentionFusion', num_heads=8),
    'pgf': 'pgf',  # the shipped PGF demo config as it is
    # the sensors (issue 21): T-RadarNet (GGF) on the LiDAR of the same scenes, and on both
    'lidar': 'ggf',
    'early-fusion': 'ggf',
    'concat': 'ggf',
    'text-routed': 'ggf',
    'text-routed-floor': 'ggf',
}
#: Sensor fusion of each two-sensor variant (None: early fusion, one flagged cloud).
SENSOR_FUSIONS = {
    'early-fusion': None,
    'concat': dict(type='ConcatConvSensorFusion'),
    'text-routed': dict(type='TextRoutedSensorFusion'),
    # every present sensor keeps at least this weight (the plain softmax collapsed onto the LiDAR)
    'text-routed-floor': dict(type='TextRoutedSensorFusion', min_weight=0.2),
}
#: The sensor folder of each sensor name of the two-sensor models.
SENSOR_FOLDERS = dict(radar=SENSOR, lidar=LIDAR)
#: Info folder (under the data root) of each variant's samples; the others read `SENSOR`'s.
INFO_DIRS = {'lidar': LIDAR, **{name: MULTI_SENSOR_INFOS for name in SENSOR_FUSIONS}}
#: Variants that read the LiDAR folder (the data then has it and its infos).
LIDAR_VARIANTS = ('lidar', *SENSOR_FUSIONS)
LIDAR_FEATURES = ['x', 'y', 'z', 'reflectance']
#: Points per pillar of the LiDAR (the paper's LiDAR setting; the radar keeps the demo's).
LIDAR_PILLAR_POINTS = 32
#: Training-time sensor dropout of the two-branch variants (as the shipped configs).
SENSOR_DROPOUT = 0.1
HEADLINE = ('EAA/mAP_3d_R11', 'DCA/mAP_3d_R11', 'EAA/mAOS_R11', 'DCA/mAOS_R11')
#: Training augmentations compared by ``--augment-effect``: the paper configs' flip only, and
#: the flip followed by the prompt-aware rotation / scaling (the demo's dataset-base pipeline).
AUGMENTS = ('flip', 'flip+rotscale')
ROT_SCALE = 'PromptAwareGlobalRotScaleTrans'
#: mmdet3d's own transform for each prompt-aware one (a VoD sample has no prompt to rewrite).
STOCK_AUGMENTS = {
    'PromptAwareRandomFlip3D': 'RandomFlip3D',
    'PromptAwareGlobalRotScaleTrans': 'GlobalRotScaleTrans',
}

METRIC_PREFIX = 'Talk2Radar/'


def variant_config(
    name: str,
    data_root: str,
    work_dir: str,
    iters: int,
    seed: int,
    val_samples: Optional[int],
    augment: Optional[str] = None,
):
    """The demo config of one variant, trained for ``iters`` iterations.

    ``augment`` (one of `AUGMENTS`) sets the training augmentation; None keeps the demo's.
    """
    from t2r_plugin.config_files import DEMO_CONFIG
    from t2r_plugin.demo import PGF_DEMO_CONFIG, demo_config

    fusion = FUSIONS[name]
    cfg = demo_config(
        data_root,
        work_dir,
        iters,
        with_text=fusion is not None,
        seed=seed,
        val_samples=val_samples,
        config=PGF_DEMO_CONFIG if fusion == 'pgf' else DEMO_CONFIG,
        info_dir=INFO_DIRS.get(name, SENSOR),
    )
    if isinstance(fusion, dict):
        cfg.model.fusion.stage = dict(fusion)
    if name == 'lidar':
        lidar_only(cfg)
    elif name in SENSOR_FUSIONS:
        two_sensors(cfg, SENSOR_FUSIONS[name])
    if name == 'no-text':
        vod_training(cfg, vod_root(data_root))
    if augment is not None:
        pipeline = cfg.train_dataloader.dataset.pipeline
        if not any(t['type'] == ROT_SCALE for t in pipeline):
            raise RuntimeError(f'the demo train pipeline has no {ROT_SCALE} to compare')
        if augment == 'flip':
            cfg.train_dataloader.dataset.pipeline = [t for t in pipeline if t['type'] != ROT_SCALE]
        elif augment != 'flip+rotscale':
            raise ValueError(f'augment must be one of {AUGMENTS}, got {augment!r}')
    cfg.default_hooks.visualization = dict(type='Det3DVisualizationHook', draw=False)
    return cfg


def lidar_only(cfg) -> None:
    """The demo T-RadarNet on the LiDAR folder (x, y, z, reflectance), as the project's
    ``..._talk2radar-lidar.py`` config is the Radar5 one on the LiDAR, in place."""
    for loader in ('train_dataloader', 'val_dataloader', 'test_dataloader'):
        for t in cfg[loader].dataset.pipeline:
            if t['type'] == 'LoadTalk2RadarPoints':
                t['use_features'] = list(LIDAR_FEATURES)
    cfg.model.data_preprocessor.voxel_layer.max_num_points = LIDAR_PILLAR_POINTS
    cfg.model.pts_voxel_encoder.in_channels = len(LIDAR_FEATURES)


def two_sensors(cfg, sensor_fusion: Optional[dict]) -> None:
    """The demo T-RadarNet on radar + LiDAR, in place: the demo-size counterpart of
    ``projects/T-RadarNet/configs/multi_sensor/`` (the same loading, joint augmentation and
    packing; ``sensor_fusion`` None: early fusion into the stock branch, else a LiDAR pillar
    branch on the same grid merged with the radar's by that module, with sensor dropout).

    Every augmentation of the demo (prompt-aware flip, rotation / scaling, range filter,
    shuffle) runs once on both clouds and the boxes (``MultiSensorAugment``); the test
    pipeline accepts a missing sensor, as the shipped configs' does.
    """
    train = cfg.train_dataloader.dataset.pipeline
    radar_features = list(train[0]['use_features'])
    features = dict(radar=radar_features, lidar=list(LIDAR_FEATURES))
    sensors = {
        name: dict(folder=folder, use_features=features[name])
        for name, folder in SENSOR_FOLDERS.items()
    }
    early = sensor_fusion is None
    load = dict(type='LoadMultiSensorPoints', sensors=sensors, backend_args=None)
    if early:
        load['early_fusion'] = True
    else:
        load['points_sensor'] = 'radar'
    pack = train[-1]
    meta_keys = (*pack['meta_keys'], 'sensor_point_counts', 'sensors')
    keys = ['points'] if early else ['points', 'points_lidar']
    pack_type = 'Pack3DDetInputs' if early else 'PackMultiSensorInputs'
    boxes = [t for t in train if t['type'] in ('LoadAnnotations3D', 'ObjectRangeFilter')]
    joint = [t for t in train[1:-1] if t not in boxes]
    cfg.train_dataloader.dataset.pipeline = [
        load,
        boxes[0],
        dict(type='MultiSensorAugment', transforms=joint),
        *boxes[1:],
        dict(type=pack_type, keys=[*keys, 'gt_bboxes_3d', 'gt_labels_3d'], meta_keys=meta_keys),
    ]
    test = cfg.val_dataloader.dataset.pipeline
    test_pipeline = [
        dict(load, allow_missing=True),
        dict(type='MultiSensorAugment', transforms=list(test[1:-1])),
        dict(type=pack_type, keys=keys, meta_keys=meta_keys),
    ]
    cfg.val_dataloader.dataset.pipeline = test_pipeline
    cfg.test_dataloader.dataset.pipeline = [dict(t) for t in test_pipeline]
    model = cfg.model
    if early:  # x, y, z, RCS, v_r, v_r_comp, time, reflectance, is_radar, is_lidar
        model.data_preprocessor.voxel_layer.max_num_points = LIDAR_PILLAR_POINTS
        model.pts_voxel_encoder.in_channels = len(radar_features) + 1 + 2
        return
    voxel_layer = dict(model.data_preprocessor.voxel_layer, max_num_points=LIDAR_PILLAR_POINTS)
    model.type = 'MultiSensorTextConditioned3DDetector'
    model.data_preprocessor.type = 'MultiSensorDataPreprocessor'
    model.data_preprocessor.sensor_voxel_layers = dict(lidar=voxel_layer)
    model.reference_sensor = 'radar'
    model.sensors = dict(
        lidar=dict(
            voxel_encoder=dict(model.pts_voxel_encoder, in_channels=len(LIDAR_FEATURES)),
            middle_encoder=dict(model.pts_middle_encoder),
        )
    )
    model.sensor_fusion = dict(sensor_fusion)
    model.sensor_dropout = SENSOR_DROPOUT


#: The sensors dropped at inference, one at a time, from every two-sensor model.
DROPPED = ('lidar', 'radar')


def dropped_infos(sensor: str) -> str:
    """The val infos (relative to the data root) without ``sensor``'s points."""
    return f'{MULTI_SENSOR_INFOS}/talk2radar_infos_val_no-{sensor}.pkl'


def write_dropped_sensor_infos(data_root: str) -> None:
    """Write, for each of `DROPPED`, the two-sensor val infos with that sensor's entry
    removed from every sample (what a frame whose file is missing gives the loader)."""
    import pickle

    from t2r_plugin.io.outputs import atomic_write
    from t2r_plugin.io.safe_load import load_info_file

    infos = load_info_file(osp.join(data_root, MULTI_SENSOR_INFOS, 'talk2radar_infos_val.pkl'))
    for sensor in DROPPED:
        kept = dict(infos)
        kept['data_list'] = [
            dict(d, sensors={k: v for k, v in d['sensors'].items() if k != SENSOR_FOLDERS[sensor]})
            for d in infos['data_list']
        ]
        atomic_write(
            osp.join(data_root, dropped_infos(sensor)), lambda f, obj=kept: pickle.dump(obj, f)
        )


def evaluate_without(cfg, sensor: str, iters: int) -> Dict[str, float]:
    """Validate the checkpoint a run of ``cfg`` saved on the val prompts without
    ``sensor``'s points (`write_dropped_sensor_infos`)."""
    import copy

    from mmengine.registry import RUNNERS

    cfg = copy.deepcopy(cfg)
    cfg.val_dataloader.dataset.ann_file = dropped_infos(sensor)
    cfg.load_from = osp.join(cfg.work_dir, f'iter_{iters}.pth')
    cfg.work_dir = osp.join(cfg.work_dir, f'no-{sensor}')
    return RUNNERS.build(cfg).val()


def vod_root(data_root: str) -> str:
    """Where the VoD layout (no prompts) of the scenes at ``data_root`` is written."""
    return data_root.rstrip('/') + '_vod'


def vod_training(cfg, root: str) -> None:
    """Train ``cfg`` on every object of the VoD infos at ``root`` (validation unchanged)."""
    train = cfg.train_dataloader.dataset
    train.type = 'VoDDataset'
    train.data_root = root
    train.ann_file = f'{SENSOR}/vod_infos_train.pkl'
    train.pipeline = [
        dict(t, type=STOCK_AUGMENTS[t['type']]) if t['type'] in STOCK_AUGMENTS else t
        for t in train.pipeline
    ]


def write_vod_layout(data_root: str, frames: int, seed: int) -> None:
    """The scenes of the synthetic set at ``data_root`` without prompts, and their VoD infos."""
    from t2r_plugin.testing import write_synthetic_set

    write_synthetic_set(vod_root(data_root), frames, seed=seed, sensor=SENSOR, prompts=False)


def strip(metrics: Dict[str, float]) -> Dict[str, float]:
    return {
        k[len(METRIC_PREFIX) :] if k.startswith(METRIC_PREFIX) else k: v for k, v in metrics.items()
    }


def breakdown_keys(metrics: Dict[str, float]) -> List[str]:
    """The mAP keys of the prompt-type and depth breakdowns, in the metric's order; groups
    without ground truth (e.g. no referent beyond 50 m) are left out."""

    def has_gt(key: str) -> bool:
        group = key[: -len('/mAP_3d_R11')]
        return (
            sum(
                v for k, v in metrics.items() if k.startswith(group + '/') and k.endswith('_num_gt')
            )
            > 0
        )

    return [k for k in metrics if k.endswith('/mAP_3d_R11') and k.count('/') >= 2 and has_gt(k)]


def main(argv: Optional[List[str]] = None) -> Dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument(
        '--device',
        default=default_device(),
        help='cpu or cuda (mmengine trains on CUDA whenever it is visible; '
        '--device cpu hides the GPU)',
    )
    parser.add_argument('--reps', type=int, default=1, help='training seeds per variant')
    parser.add_argument(
        '--frames', type=int, default=3334, help='synthetic frames (60 %% of them train)'
    )
    parser.add_argument('--prompts-per-frame', type=int, default=3)
    parser.add_argument(
        '--iters',
        type=int,
        default=1000,
        help='training iterations, batch 4 (1000: about 2/3 of an epoch of the '
        '~6,000 training prompts)',
    )
    parser.add_argument(
        '--val-samples', type=int, default=None, help='evaluate the first N validation prompts only'
    )
    parser.add_argument(
        '--variants', nargs='+', default=[n for n in FUSIONS if n != 'pgf'], choices=list(FUSIONS)
    )
    parser.add_argument(
        '--augment-effect',
        action='store_true',
        help='train T-RadarNet with flip only and with flip + prompt-aware rotation/scaling, '
        'print both and the difference (instead of --variants)',
    )
    parser.add_argument('--seed', type=int, default=0, help='data seed (and first model seed)')
    parser.add_argument('--work-dir', default=None, help='keep data and checkpoints here')
    parser.add_argument('--out', type=Path, default=None, help='results folder')
    args = parser.parse_args(argv)
    if args.device == 'cpu':
        os.environ['CUDA_VISIBLE_DEVICES'] = ''  # before mmengine looks for a GPU
    from t2r_plugin.config_files import DEMO_CONFIG
    from t2r_plugin.demo import train_and_evaluate
    from t2r_plugin.errors import InvalidInputError

    start = time.time()
    work, tmp = work_folder(args.work_dir)
    data_root = osp.join(work, 'data')
    t0 = time.time()
    lidar = not args.augment_effect and any(v in LIDAR_VARIANTS for v in args.variants)
    summary = make_synthetic_set(
        data_root,
        args.frames,
        seed=args.seed,
        prompts_per_frame=args.prompts_per_frame,
        lidar=lidar,
    )
    if lidar:
        write_dropped_sensor_infos(data_root)
    if 'no-text' in args.variants and not args.augment_effect:
        write_vod_layout(data_root, args.frames, args.seed)
    data_seconds = time.time() - t0
    print(
        f'[grounding] {args.frames} frames ({summary["splits"]}), {summary["prompts"]} prompts '
        f'in {data_seconds:.0f} s',
        flush=True,
    )

    # (column label, variant, augmentation) of every model trained
    if args.augment_effect:
        plan = [(f't-radarnet/{a}', 't-radarnet', a) for a in AUGMENTS]
    else:
        plan = [(name, name, None) for name in args.variants]
    labels = [label for label, _, _ in plan]
    # each two-sensor model again on the same prompts with one sensor's points gone
    for label, variant, _ in plan:
        if variant in SENSOR_FUSIONS:
            labels += [f'{label}/no-{sensor}' for sensor in DROPPED]
    runs: Dict[str, List[Dict[str, float]]] = {}
    failures: Dict[str, List[str]] = {}
    seconds: Dict[str, List[float]] = {}
    for name, variant, augment in plan:
        for rep in range(args.reps):
            seed = args.seed + rep
            t0 = time.time()
            cfg = variant_config(
                variant,
                data_root,
                osp.join(work, f'{name.replace("/", "-")}-seed{seed}'),
                args.iters,
                seed,
                args.val_samples,
                augment=augment,
            )
            print(
                f'[grounding] training {name} (seed {seed}) for {args.iters} iterations', flush=True
            )
            try:
                metrics = strip(train_and_evaluate(cfg))
            except (InvalidInputError, FloatingPointError) as err:
                # A diverged model (NaN/inf boxes) is a result, not a crash of the benchmark:
                # record it and go on with the other variants.
                print(f'[grounding] {name} (seed {seed}) FAILED: {err}', flush=True)
                failures.setdefault(name, []).append(f'seed {seed}: {err}')
                metrics = None
            if metrics is not None:
                runs.setdefault(name, []).append(metrics)
                if variant in SENSOR_FUSIONS:
                    for sensor in DROPPED:
                        print(f'[grounding] {name} (seed {seed}) without the {sensor}', flush=True)
                        dropped = strip(evaluate_without(cfg, sensor, args.iters))
                        runs.setdefault(f'{name}/no-{sensor}', []).append(dropped)
            seconds.setdefault(name, []).append(time.time() - t0)
    if tmp is not None:
        tmp.cleanup()

    figures = {
        name: {
            k: statistics.median(m[k] for m in ms if k in m)
            for k in ms[0]
            if isinstance(ms[0][k], (int, float))
        }
        for name, ms in runs.items()
    }
    first = next(iter(figures.values()), {})
    rows = list(HEADLINE) + breakdown_keys(first)
    col = 13
    col = max(col, *(len(n) + 2 for n in labels))
    header = f'{"3D AP R11 (median of " + str(args.reps) + ")":<34}' + ''.join(
        f'{n:>{col}}' for n in labels
    )
    print(
        f'\nGrounding on held-out synthetic prompts ({int(first.get("num_samples", 0))} val '
        f'samples), {args.iters} iterations x batch 4, device {args.device}\n{header}\n'
        + '-'
        * len(header)
    )
    for key in rows:
        vals = ''.join(
            f'{figures[n][key]:>{col}.2f}'
            if key in figures.get(n, {})
            else f'{"failed" if n in failures and n not in figures else "-":>{col}}'
            for n in labels
        )
        print(f'{key:<34}{vals}')
    verdict = None
    if 't-radarnet' in figures and 'text-blind' in figures:
        gap = {
            a: figures['t-radarnet'][f'{a}/mAP_3d_R11'] - figures['text-blind'][f'{a}/mAP_3d_R11']
            for a in ('EAA', 'DCA')
        }
        verdict = dict(gap_map_points=gap, text_ahead=all(v > 0 for v in gap.values()))
        print(f'T-RadarNet - text-blind: EAA {gap["EAA"]:+.2f}, DCA {gap["DCA"]:+.2f} mAP points')
    augment_effect = None
    flip, rotscale = (f't-radarnet/{a}' for a in AUGMENTS)
    if flip in figures and rotscale in figures:
        augment_effect = {
            key: figures[rotscale][key] - figures[flip][key]
            for key in rows
            if key in figures[flip] and key in figures[rotscale]
        }
        print(f'\n{"flip+rotscale - flip (points)":<34}')
        for key, diff in augment_effect.items():
            print(f'{key:<34}{diff:>+{col}.2f}')
    total = time.time() - start
    print(
        f'total {total:.0f} s (data {data_seconds:.0f} s; training + evaluation: '
        + ', '.join(f'{n} {statistics.median(s):.0f} s' for n, s in seconds.items())
        + ')'
    )

    result = dict(
        benchmark='grounding',
        machine=machine_info(args.device),
        versions=stack_versions(),
        settings=dict(
            frames=args.frames,
            prompts_per_frame=args.prompts_per_frame,
            iters=args.iters,
            batch=4,
            val_samples=args.val_samples,
            reps=args.reps,
            seed=args.seed,
            augment_effect=args.augment_effect,
            model='configs/' + DEMO_CONFIG,
        ),
        data=summary,
        figures=figures,
        runs=runs,
        failures=failures,
        verdict=verdict,
        augment_effect=augment_effect,
        seconds=dict(total=total, data=data_seconds, per_variant=seconds),
    )
    path = write_json('grounding', result, args.out)
    print(f'wrote {path}')
    return result


if __name__ == '__main__':
    main()
