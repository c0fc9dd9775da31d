"""``t2r demo``: synthetic data → two trained detectors → metrics → pictures.

On the embedded default (no data, no network) it

1. writes a synthetic Talk2Radar set (``t2r synth``) and converts it (``t2r create-data``);
2. trains the demo-size T-RadarNet (``DEMO_CONFIG`` in the shipped configs: the paper's GGF;
   ``fusion='pgf'``: Place-Gated Fusion, ``PGF_DEMO_CONFIG``) with mmengine's Runner, and the
   same detector without text (its stock CenterPoint) for the same budget;
3. evaluates both on the validation prompts with ``Talk2RadarMetric`` and with the
   counterfactual prompt pairs of :mod:`t2r_plugin.evaluation.functional.prompt_following` (does the
   answer move with "left" / "right", the depth band, the motion, the speed, the class?);
4. renders pictures (camera view beside the BEV) of several validation prompts with the
   trained T-RadarNet, and one frame asked for the same class "on the left" and "on the right";
5. prints where everything is, the EAA / DCA mAP and the contrasts of both models.
"""

from __future__ import annotations

import copy
import json
import os
import os.path as osp
import re
import time
from typing import Dict, List, Optional

import mmengine
import numpy as np
from mmengine.config import Config, ConfigDict

from t2r_plugin.config_files import (
    DEMO_CONFIG,
    PGF_DEMO_CONFIG,
    PHP_DEMO_CONFIG,
    PHP_REPLAY_DEMO_CONFIG,
    config_file,
)

SENSOR = 'radar_5frames'
#: (frames, iterations, validation samples) of the two sizes; the default fits 15 minutes on
#: 2 CPU cores, ``--quick`` about one minute.
SIZES = {'default': (600, 400, None), 'quick': (20, 6, 12)}
#: The config of each ``t2r demo --fusion`` choice.
FUSION_CONFIGS = {
    'ggf': DEMO_CONFIG,
    'pgf': PGF_DEMO_CONFIG,
    'ggf-php': PHP_DEMO_CONFIG,
    'ggf-php-replay': PHP_REPLAY_DEMO_CONFIG,
}
KEY_FIGURES = ('EAA/mAP_3d_R11', 'DCA/mAP_3d_R11', 'EAA/mAOS_R11', 'DCA/mAOS_R11')


def text_blind(model_cfg: ConfigDict) -> ConfigDict:
    """The stock detector under a ``TextConditioned3DDetector`` config: same parts, no text."""
    cfg = copy.deepcopy(model_cfg)
    if cfg.get('type') != 'TextConditioned3DDetector':
        return cfg
    cfg['type'] = cfg.pop('detector_type')
    for key in ('text_encoder', 'fusion', 'prompt_key', 'heatmap_prior', 'referent_loss'):
        cfg.pop(key, None)
    return cfg


def demo_config(
    data_root: str,
    work_dir: str,
    iters: int,
    with_text: bool,
    seed: int = 0,
    val_samples: Optional[int] = None,
    config: str = DEMO_CONFIG,
    info_dir: str = SENSOR,
) -> Config:
    """A demo config pointed at ``data_root`` and sized to ``iters`` iterations.

    Args:
        data_root: The synthetic set.
        work_dir: Where the run writes.
        iters: Training iterations (the name of the config the Runner dumps says so:
            ``...-<iters>iter_...``).
        with_text: False: the stock detector without text (`text_blind`).
        seed: Training seed.
        val_samples: Validate on the first N prompts only.
        config: The shipped config, relative to `CONFIG_ROOT` (`DEMO_CONFIG`: GGF,
            `PGF_DEMO_CONFIG`: PGF).
        info_dir: The folder of the info files under ``data_root`` (the sensor's; e.g.
            ``lidar-radar5`` for a two-sensor conversion).
    """
    loaded = Config.fromfile(str(config_file(config)))
    # Name the config after what it runs (the Runner dumps it under this name).
    name = re.sub(r'-\d+iter_', f'-{iters}iter_', osp.basename(loaded.filename))
    cfg = Config(
        loaded.to_dict(),
        cfg_text=loaded.text,
        filename=osp.join(osp.dirname(loaded.filename), name),
    )
    # The one data key, as in the shipped configs: the config saved beside the checkpoint
    # then follows `--cfg-options data_root=NEW` (Talk2RadarRunner gives it to the datasets).
    cfg.data_root = data_root
    for split, loader in (
        ('train', 'train_dataloader'),
        ('val', 'val_dataloader'),
        ('val', 'test_dataloader'),  # the test split has no labels
    ):
        cfg[loader].dataset.pop('data_root', None)
        cfg[loader].dataset.ann_file = f'{info_dir}/talk2radar_infos_{split}.pkl'
    if val_samples:
        cfg.val_dataloader.dataset.indices = val_samples
    for evaluator in ('val_evaluator', 'test_evaluator'):  # the metric reads its dataset's file
        if isinstance(cfg.get(evaluator), dict):
            cfg[evaluator].pop('ann_file', None)
    # IterBasedTrainLoop validates once, at the last iteration
    cfg.train_cfg = dict(type='IterBasedTrainLoop', max_iters=iters, val_interval=iters)
    warmup = min(20, max(1, iters // 5))
    cfg.param_scheduler = [
        dict(type='LinearLR', start_factor=0.1, by_epoch=False, begin=0, end=warmup),
        dict(
            type='CosineAnnealingLR',
            by_epoch=False,
            begin=warmup,
            end=iters,
            T_max=max(1, iters - warmup),
            eta_min=2e-5,
        ),
    ]
    cfg.default_hooks.checkpoint = dict(
        type='CheckpointHook', by_epoch=False, interval=iters, max_keep_ckpts=1
    )
    cfg.default_hooks.logger = dict(type='LoggerHook', interval=max(1, min(20, iters // 10)))
    cfg.randomness = dict(seed=seed)
    cfg.work_dir = work_dir
    if not with_text:
        cfg.model = text_blind(cfg.model)
        # a stock head would read the distractors' negative labels
        cfg.train_dataloader.dataset.pop('frame_distractors', None)
    return cfg


def write_distractor_infos(cfg: Config, data_root: str, seed: int) -> Optional[str]:
    """Write the VoD info file a config's training set takes its distractors from.

    A config whose ``train_dataloader.dataset.frame_distractors`` is a path (every object of
    each frame; ``configs/demo/*_ggf-php-replay_*``) needs the VoD labels of the same frames;
    for a synthetic set they are rebuilt from its seed
    (:func:`~t2r_plugin.datasets.synthetic.object_infos.write_object_infos`).

    Returns:
        The file written, or None when the config names none.

    Raises:
        ValueError: The config names another file than the one written (relative to
            ``data_root``).
    """
    from t2r_plugin.datasets.synthetic.object_infos import OBJECT_INFOS, write_object_infos

    path = cfg.train_dataloader.dataset.get('frame_distractors')
    if not isinstance(path, str):
        return None
    if osp.abspath(osp.join(data_root, path)) != osp.abspath(osp.join(data_root, OBJECT_INFOS)):
        raise ValueError(
            f"{cfg.filename}: frame_distractors={path!r} is not the file the synthetic set's "
            f'every-object infos are written to ({OBJECT_INFOS})'
        )
    return write_object_infos(data_root, seed, SENSOR)


def train_and_evaluate(cfg: Config) -> Dict[str, float]:
    """Train with mmengine's Runner, save the last checkpoint, evaluate on the val split.

    The metrics are those of the validation the training loop runs at its last iteration
    (mmengine's RuntimeInfoHook keeps them in the message hub as ``val/<key>``).
    """
    from mmengine.registry import RUNNERS

    runner = RUNNERS.build(cfg)  # runner_type: Talk2RadarRunner (the top-level data_root)
    runner.train()
    metrics = {
        key[len('val/') :]: float(buf.current())
        for key, buf in runner.message_hub.log_scalars.items()
        if key.startswith('val/')
    }
    if not metrics:
        raise RuntimeError(f'{cfg.work_dir}: training finished without a validation result')
    return metrics


def render_validation_pictures(
    cfg: Config, checkpoint: str, out_dir: str, frames: int = 2, score_thr: float = 0.3
) -> List[str]:
    """Pictures of every prompt of the first ``frames`` validation frames (camera + BEV)."""
    from mmdet3d.registry import DATASETS

    from t2r_plugin.apis import Talk2RadarInferencer
    from t2r_plugin.datasets.talk2radar_dataset import Talk2RadarDataset  # noqa: F401
    from t2r_plugin.progress import track
    from t2r_plugin.visualization import render_scene

    os.makedirs(out_dir, exist_ok=True)
    inferencer = Talk2RadarInferencer(cfg, checkpoint)
    dataset_cfg = copy.deepcopy(cfg.val_dataloader.dataset)
    dataset_cfg.pop('indices', None)
    dataset_cfg.setdefault('data_root', cfg.get('data_root'))
    dataset = DATASETS.build(dataset_cfg)
    by_frame: Dict[str, List[int]] = {}
    for i in range(len(dataset)):
        by_frame.setdefault(dataset.get_data_info(i)['frame_id'], []).append(i)
    written = []
    for frame_id in track(list(by_frame)[:frames], desc='t2r demo: pictures'):
        indices = by_frame[frame_id]
        infos = [dataset.get_data_info(i) for i in indices]
        prompts = [info['prompt'] for info in infos]
        points = inferencer.load_points(infos[0]['lidar_points']['lidar_path'])
        results = inferencer(points, prompts, score_thr=score_thr)
        for idx, info, res in zip(indices, infos, results):
            ann = dataset[idx]['data_samples'].eval_ann_info
            out = osp.join(out_dir, f'{info["prompt_id"]}.png')
            cam = info['images']['CAM2']  # the camera view beside the BEV when there is an image
            render_scene(
                points,
                res['prompt'],
                image=osp.join(dataset.data_root, cam['img_path']) if cam['img_path'] else None,
                lidar2cam=np.asarray(cam['lidar2cam']),
                cam2img=np.asarray(cam['cam2img']),
                gt_boxes=ann['gt_bboxes_3d'],
                gt_labels=list(ann['gt_labels_3d']),
                pred_boxes=res['bboxes_3d'],
                pred_scores=res['scores_3d'],
                pred_labels=res['labels_3d'],
                class_names=inferencer.class_names,
                out_file=out,
            )
            written.append(out)
    return written


def render_side_pair(
    cfg: Config,
    checkpoint: str,
    data_root: str,
    seed: int,
    out_dir: str,
    score_thr: float = 0.1,
    prompt_sampling: str = 'random',
    max_frames: int = 20,
) -> Optional[dict]:
    """One frame asked for the same class "on the left" and "on the right": two pictures.

    The frame is the first validation frame with objects of one class on both sides on which
    the model answers both prompts (a box of any score under each); the frames with such a
    pair where it does not are listed as skipped (at most ``max_frames`` frames with a pair
    are tried; when none is answered, the first pair is drawn as it is). The prompts are the
    grammar's wording; the pictures draw the answers from ``score_thr`` (the demo's models
    score 0.1-0.4 at 400 iterations); per prompt, the score-weighted share of all its answers
    that lie on the left is returned beside the pictures (None: no answer).

    Returns:
        ``dict(frame, prompts, pictures, left_share, skipped_frames)``, or None when no
        validation frame has such a pair.
    """
    from t2r_plugin.apis import Talk2RadarInferencer
    from t2r_plugin.datasets.synthetic import synthesize_frame
    from t2r_plugin.evaluation.functional.prompt_following import (
        answer_satisfies,
        counterfactual_prompts,
    )
    from t2r_plugin.visualization import render_scene

    with open(osp.join(data_root, SENSOR, 'ImageSets', 'val.txt')) as f:
        frame_ids = [line.strip() for line in f if line.strip()]
    rng = np.random.default_rng(seed)
    inferencer = None
    tried = []  # the ids of the frames with a pair, in order
    first = chosen = None  # (frame id, frame, objects, pair, points, results)
    for fid in frame_ids:
        frame = synthesize_frame(
            int(fid), seed=seed, sensor=SENSOR, prompt_sampling=prompt_sampling
        )
        objects = [o.kinematics for o in frame.objects]
        side = [
            p
            for p in counterfactual_prompts(objects, rng).prompts
            if p.attribute == 'side' and p.wording == 'grammar'
        ]
        if len(side) < 2:
            continue
        pair = [p for p in side if p.category == side[0].category][:2]
        inferencer = inferencer or Talk2RadarInferencer(cfg, checkpoint)
        points_file = osp.join(data_root, SENSOR, 'training', 'velodyne', f'{fid}.bin')
        points = inferencer.load_points(points_file)
        results = inferencer(points, [p.text for p in pair])
        tried.append(fid)
        candidate = (fid, frame, objects, pair, points, results)
        first = first or candidate
        if all(len(res['scores_3d']) for res in results):
            chosen = candidate
            break
        if len(tried) == max_frames:
            break
    if first is None:
        return None
    fid, frame, objects, pair, points, results = chosen or first
    os.makedirs(out_dir, exist_ok=True)
    names = inferencer.class_names
    pictures, left_share = [], {}
    for p, res in zip(pair, results):
        gt = np.array(
            [
                [*frame.objects[i].center, *frame.objects[i].size, frame.objects[i].heading]
                for i in p.referents
            ]
        ).reshape(-1, 7)
        out = osp.join(out_dir, f'side_{fid}_{p.value}.png')
        render_scene(
            points,
            p.text,
            gt_boxes=gt,
            gt_labels=[names.index(p.category)] * len(gt),
            pred_boxes=np.asarray(res['bboxes_3d']).reshape(-1, 7),
            pred_scores=res['scores_3d'],
            pred_labels=res['labels_3d'],
            class_names=names,
            score_thr=score_thr,
            out_file=out,
        )
        pictures.append(out)
        scores = np.asarray(res['scores_3d'], dtype=np.float64)
        centers = np.asarray(res['bboxes_3d'], dtype=np.float64).reshape(-1, 7)[:, :2]
        on_left = answer_satisfies('side', 'left', centers, res['labels_3d'], objects, names)
        left_share[p.value] = (
            float((scores * on_left).sum() / scores.sum()) if scores.sum() > 0 else None
        )
    return dict(
        frame=fid,
        prompts=[p.text for p in pair],
        pictures=pictures,
        left_share=left_share,
        skipped_frames=[f for f in tried if f != fid],
    )


def run_demo(
    out: str = 'outputs/demo',
    frames: Optional[int] = None,
    iters: Optional[int] = None,
    quick: bool = False,
    seed: int = 0,
    fusion: str = 'ggf',
    prompt_sampling: str = 'random',
) -> dict:
    """Run the whole demo; returns (and writes to ``out/summary.json``) the summary.

    ``fusion`` picks T-RadarNet's config (:data:`FUSION_CONFIGS`); ``prompt_sampling`` the
    synthetic set's prompts (``t2r synth --prompt-sampling``).
    """
    from t2r_plugin.datasets.synthetic import generate_dataset
    from t2r_plugin.datasets.vod_converter import create_info_files
    from t2r_plugin.evaluation.functional.prompt_following import evaluate_prompt_following

    if fusion not in FUSION_CONFIGS:
        raise ValueError(f'fusion must be one of {tuple(FUSION_CONFIGS)}, got {fusion!r}')
    start = time.time()
    default_frames, default_iters, val_samples = SIZES['quick' if quick else 'default']
    frames = frames or default_frames
    iters = iters or default_iters
    out = osp.abspath(out)
    data_root = osp.join(out, 'data')
    mmengine.mkdir_or_exist(out)

    print(f'[t2r demo] 1/4 writing {frames} synthetic frames to {data_root}', flush=True)
    synth = generate_dataset(
        data_root, num_frames=frames, seed=seed, sensor=SENSOR, prompt_sampling=prompt_sampling
    )
    create_info_files(data_root, sensor=SENSOR, out_dir=osp.join(data_root, SENSOR))

    runs = {}
    for phase, (name, with_text) in enumerate((('t-radarnet', True), ('text-blind', False)), 2):
        # the runner logs its own ETA every logger interval
        print(f'[t2r demo] {phase}/4 training {name} for {iters} iterations', flush=True)
        cfg = demo_config(
            data_root,
            osp.join(out, name),
            iters,
            with_text,
            seed,
            val_samples,
            FUSION_CONFIGS[fusion],
        )
        if with_text and write_distractor_infos(cfg, data_root, seed):
            print(f'[t2r demo] every object of the training frames: {SENSOR}/vod_infos_train.pkl')
        metrics = train_and_evaluate(cfg)
        checkpoint = osp.join(out, name, f'iter_{iters}.pth')
        print(f'[t2r demo] {name}: counterfactual prompt pairs on the val frames', flush=True)
        following = evaluate_prompt_following(
            cfg,
            checkpoint,
            data_root,
            seed,
            SENSOR,
            max_frames=val_samples,
            prompt_sampling=prompt_sampling,
        )
        runs[name] = dict(
            config=cfg,
            config_file=osp.join(out, name, osp.basename(cfg.filename)),
            metrics=metrics,
            checkpoint=checkpoint,
            prompt_following=following,
        )

    print('[t2r demo] 4/4 rendering pictures of validation prompts', flush=True)
    model = runs['t-radarnet']
    pictures = render_validation_pictures(
        model['config'], model['checkpoint'], osp.join(out, 'pictures')
    )
    side_pair = render_side_pair(
        model['config'],
        model['checkpoint'],
        data_root,
        seed,
        osp.join(out, 'pictures'),
        prompt_sampling=prompt_sampling,
    )
    summary = dict(
        out=out,
        data_root=data_root,
        frames=frames,
        iterations=iters,
        fusion=fusion,
        prompt_sampling=prompt_sampling,
        prompts=synth.get('prompts'),
        seconds=round(time.time() - start, 1),
        pictures=pictures,
        side_pair=side_pair,
        models={
            name: dict(
                config=run['config_file'],
                checkpoint=run['checkpoint'],
                metrics=run['metrics'],
                prompt_following=run['prompt_following']['summary'],
                prompt_following_frames=run['prompt_following']['frames'],
            )
            for name, run in runs.items()
        },
    )
    with open(osp.join(out, 'summary.json'), 'w') as f:
        json.dump(summary, f, indent=2)
    print(format_summary(summary), flush=True)
    return summary


def _figure(metrics: Dict[str, float], key: str) -> str:
    for k, v in metrics.items():
        if k.endswith(key):
            return f'{v:8.2f}'
    return '       -'


def format_summary(summary: dict) -> str:
    """The closing text of ``t2r demo``: where the outputs are and the key figures."""
    lines = [
        '',
        f't2r demo finished in {summary["seconds"]:.0f} s: {summary["frames"]} synthetic frames, '
        f'{summary["iterations"]} training iterations per model',
        f'  outputs      {summary["out"]}',
        f'  data         {summary["data_root"]}',
        f'  summary      {osp.join(summary["out"], "summary.json")}',
        f'  pictures     {osp.join(summary["out"], "pictures")} ({len(summary["pictures"])} PNG)',
    ]
    for model in summary['models'].values():
        lines.append(f'  checkpoint   {model["checkpoint"]}')
    lines += ['', '  validation (3D AP, 11 recall points)   EAA mAP  DCA mAP  EAA mAOS DCA mAOS']
    labels = {
        't-radarnet': f'T-RadarNet ({summary.get("fusion", "ggf").upper()}, with the prompt)',
        'text-blind': 'same detector without text',
    }
    for name, model in summary['models'].items():
        figures = ' '.join(_figure(model['metrics'], k) for k in KEY_FIGURES)
        lines.append(f'  {labels.get(name, name):<38} {figures}')
    following = {
        labels.get(name, name): model['prompt_following']
        for name, model in summary['models'].items()
        if 'prompt_following' in model
    }
    if following:
        from t2r_plugin.evaluation.functional.prompt_following import format_contrasts

        for wording in ('grammar', 'paraphrase'):
            lines += ['', '  counterfactual prompt pairs: contrast / referent AP']
            lines += ['  ' + line for line in format_contrasts(following, wording)]
    pair = summary.get('side_pair')
    if pair:
        shares = ', '.join(
            f'"{text}": {share:.2f}' if share is not None else f'"{text}": no answer'
            for text, share in zip(pair['prompts'], pair['left_share'].values())
        )
        skipped = pair.get('skipped_frames') or []
        lines += [
            '',
            f'  left / right pair (frame {pair["frame"]}), share of the answer on the left: '
            f'{shares}',
        ]
        if all(share is not None for share in pair['left_share'].values()):
            if skipped:
                lines.append(
                    f'  (frames with a pair and no answer to one of its prompts, skipped: '
                    f'{", ".join(skipped)})'
                )
        else:
            tried = f' (tried also {", ".join(skipped)})' if skipped else ''
            lines.append(
                f'  (no frame with a pair is answered under both prompts{tried}: the first is '
                f'drawn)'
            )
        lines += [f'  picture      {p}' for p in pair['pictures']]
    return '\n'.join(lines)
