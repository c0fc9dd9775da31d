"""``t2r infer``: answer prompts on one frame with a trained model."""

from __future__ import annotations

import argparse
import math
import os
from typing import List, Tuple

from t2r_plugin.cli.stack import load_stack


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``infer`` subcommand to ``sub``."""
    p = sub.add_parser('infer', help='answer prompts on one frame with a trained model')
    p.add_argument('config', help='model config file')
    p.add_argument('checkpoint', help='checkpoint (.pth)')
    p.add_argument(
        '--points',
        required=True,
        action='append',
        metavar='[SENSOR=]FILE',
        help="point file (.bin) of the config's sensor; for a multi-sensor config one "
        '--points SENSOR=FILE per sensor (radar_5frames=R.bin --points lidar=L.bin); a sensor '
        'its test pipeline allows to be missing may be left out',
    )
    p.add_argument(
        '--prompt',
        action='append',
        default=None,
        help='a prompt; repeat for several prompts on the same frame. Optional for a '
        'text-blind detector (configs/vod/): without it, its boxes once',
    )
    p.add_argument(
        '--calib',
        action='append',
        default=None,
        metavar='[SENSOR=]FILE',
        help="the frame's KITTI calib file: adds camera-frame labels; needed by configs whose "
        'test pipeline keeps the camera field of view (CameraFOVFilter: configs/vod/). For a '
        "multi-sensor config one --calib SENSOR=FILE per sensor (each folder's own calib "
        "file): every given sensor's, and the frame sensor's (the frame of the boxes, lidar "
        'for the shipped configs) whenever another sensor is given',
    )
    p.add_argument(
        '--score-thr',
        type=float,
        default=None,
        help="drop boxes below this score, in [0, 1]; below the model's own threshold "
        "(test_cfg), the model's is lowered to it. Default: the model's",
    )
    p.add_argument(
        '--cfg-options',
        nargs='+',
        default=[],
        metavar='KEY=VALUE',
        help="override config keys, as mmdet3d's tools do (e.g. model.test_cfg.pts.nms_thr=0.1)",
    )
    p.add_argument(
        '--labels',
        default=None,
        metavar='FILE.txt',
        help="the frame's KITTI label file (label_2, with --calib): --show and --html draw its "
        "objects of the model's classes: as ground truth without --prompt, else as the "
        "frame's objects (which of them a prompt means is not in a label file)",
    )
    p.add_argument('--device', default='cpu', help='torch device: cpu, cuda, cuda:0 ...')
    p.add_argument(
        '--allow-partial',
        action='store_true',
        help='load a checkpoint that does not fit the model as far as it fits (warned); '
        'by default missing or unexpected weights are an error',
    )
    p.add_argument(
        '--prompt-batch',
        type=int,
        default=None,
        metavar='N',
        help='prompts run through the model together (default 16; the answers do not depend '
        'on it, memory grows with it, not with the number of prompts)',
    )
    p.add_argument(
        '--max-points',
        type=int,
        default=None,
        metavar='N',
        help='refuse a point file of more points than this (default 5,000,000; checked from '
        'the file size before reading)',
    )
    p.add_argument('--json', default=None, help='write the results to this JSON file')
    p.add_argument(
        '--image',
        default=None,
        metavar='FILE.jpg',
        help="the frame's camera image (image_2, with --calib): --show draws the camera view "
        'beside the BEV; its size bounds the camera field of view and the image boxes '
        "(default: VoD's 1936 x 1216)",
    )
    p.add_argument(
        '--show',
        default=None,
        metavar='OUT.png',
        help='picture of the first prompt (OUT_<k>.png for prompt k > 0): the camera view '
        'beside the BEV with --image and --calib, else the BEV alone',
    )
    p.add_argument(
        '--html',
        default=None,
        metavar='OUT.html',
        help='interactive 3D page of every prompt (one self-contained file, no network needed)',
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load the model, answer every prompt, print the boxes, write JSON / pictures."""
    load_stack()
    from t2r_plugin.io.vod_release import point_limit

    with point_limit(args.max_points):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from t2r_plugin.apis import Talk2RadarInferencer
    from t2r_plugin.apis.infer_options import lower_score_thresholds, parse_cfg_options
    from t2r_plugin.apis.inferencer import (
        check_prompt_batch,
        check_score_thr,
        load_config,
        needs_calibration,
        normalize_prompt,
        read_points_for,
        takes_prompts,
    )
    from t2r_plugin.apis.multi_sensor_inputs import multi_sensor_spec, read_sensor_frame
    from t2r_plugin.io.kitti import read_calib, read_label_file
    from t2r_plugin.io.outputs import check_output_file, output_group

    # Everything that can be checked is checked before the model is built and run.
    if args.score_thr is not None:
        check_score_thr(args.score_thr)
    if args.prompt_batch is not None:
        check_prompt_batch(args.prompt_batch)
    prompts = args.prompt or []
    for i, prompt in enumerate(prompts):
        normalize_prompt(prompt, i)
    cfg = load_config(args.config)
    if args.cfg_options:
        cfg.merge_from_dict(parse_cfg_options(args.cfg_options))
    if not prompts and takes_prompts(cfg):
        raise ValueError(f'{args.config}: its model answers prompts; give --prompt TEXT')
    spec = multi_sensor_spec(cfg)
    points, calib = sensor_arguments(args, cfg, spec)
    # the calibration of the frame the boxes are in (the camera view, the label file's boxes)
    frame_calib = calib if spec is None else calib.get(spec.frame_sensor)
    calibrated = needs_calibration(cfg)
    if spec is not None:
        read_sensor_frame(spec, points, calib, bool(calibrated))  # every sensor rule, files
    elif calibrated and not calib:
        raise ValueError(
            f'{args.config}: its test pipeline has {", ".join(calibrated)} (the camera field '
            "of view): give --calib FILE, the frame's KITTI calibration"
        )
    if args.score_thr is not None:
        for key, old in lower_score_thresholds(cfg.model, args.score_thr).items():
            print(f'{key}: {old} -> {args.score_thr} (--score-thr)')
    if args.labels:
        if not frame_calib:
            raise ValueError(f'--labels {args.labels}: camera-frame labels need --calib')
        if not (args.show or args.html):
            raise ValueError(f'--labels {args.labels}: only --show and --html draw them')
        from t2r_plugin.io.vod_release import check_class_name

        for obj in read_label_file(args.labels):  # as create-data, before the model runs
            check_class_name(obj.name, args.labels)
    if spec is None:
        read_points_for(cfg, points)  # as the config's sensor and point loader read it
        if calib:
            read_calib(calib)
    if not os.path.isfile(args.checkpoint):
        raise FileNotFoundError(f'checkpoint not found: {args.checkpoint}')
    if args.json:
        check_output_file(args.json, '--json file')
    pictures = _picture_paths(args.show, max(1, len(prompts))) if args.show else []
    for out in pictures:
        check_output_file(out, '--show picture')
    if args.html:
        check_output_file(args.html, '--html page')
    image = None
    if args.image:
        from t2r_plugin.visualization.camera import load_image

        if not frame_calib:
            raise ValueError(f'--image {args.image}: the camera view needs --calib (P2, R0_rect, '
                             f'Tr_velo_to_cam of the frame)')  # fmt: skip
        image = load_image(args.image)
    inferencer = Talk2RadarInferencer(
        cfg,
        args.checkpoint,
        device=args.device,
        allow_partial=args.allow_partial,
        prompt_batch=args.prompt_batch,
    )
    results = inferencer(
        points,
        prompts or None,
        calib=calib,
        score_thr=args.score_thr or 0.0,
        image=image,
    )
    for res in results:
        for line in box_table(res):
            print(line)
    inputs = dict(points=points, calib=calib, frame_calib=frame_calib)
    with output_group():  # --json, --show and --html: all written, or none changed
        _write_outputs(args, inferencer, results, pictures, image, prompts, inputs)
    return 0


def sensor_arguments(args: argparse.Namespace, cfg, spec) -> Tuple[object, object]:
    """``(points, calib)`` for the inferencer from the repeatable ``--points`` / ``--calib``.

    A single-sensor config takes one ``--points FILE`` and at most one ``--calib FILE``
    (``SENSOR=FILE`` naming its own sensor is accepted too); a multi-sensor config takes
    ``SENSOR=FILE`` values, given as ``{sensor: file}`` dicts.

    Raises:
        InvalidInputError: A value that does not fit the config, naming it.
    """
    from t2r_plugin.apis.multi_sensor_inputs import split_sensor_args
    from t2r_plugin.errors import InvalidInputError

    if spec is not None:
        return split_sensor_args(args.points, '--points'), split_sensor_args(
            args.calib or [], '--calib'
        )
    sensor = cfg.get('sensor', 'radar_5frames')
    values = []
    for option, given in (('--points', args.points), ('--calib', args.calib or [])):
        if len(given) > 1:
            raise InvalidInputError(
                f'{option} is given {len(given)} times but {args.config} reads one sensor '
                f'({sensor}): give one {option} FILE'
            )
        value = given[0] if given else None
        if value is not None and not os.path.exists(value) and '=' in value:
            named, _, path = value.partition('=')
            if named != sensor:
                raise InvalidInputError(
                    f'{option} {value}: {args.config} reads one sensor, {sensor}, not {named!r}'
                )
            value = path
        values.append(value)
    return values[0], values[1]


def _write_outputs(args, inferencer, results, pictures, image, prompts, inputs) -> None:
    """Write what --json, --show and --html ask for (inside one output group)."""
    from t2r_plugin.apis.infer_options import ground_truth_boxes
    from t2r_plugin.io.outputs import atomic_write_json

    if args.json:
        atomic_write_json(args.json, results)
    drawn, objects = results, None
    points, calib = inputs['points'], inputs['calib']
    if args.labels:
        classes = inferencer.class_names
        boxes, labels, left_out = ground_truth_boxes(args.labels, inputs['frame_calib'], classes)
        found = f'{len(boxes)} boxes from {args.labels} ({left_out} of other classes)'
        if prompts:  # a label file does not say which objects a prompt means
            print(f"the frame's objects: {found}")
            objects = dict(bboxes_3d=boxes, labels_3d=labels)
        else:
            print(f'ground truth: {found}')
            drawn = [dict(r, gt_bboxes_3d=boxes, gt_labels_3d=labels) for r in results]
    multi = isinstance(points, dict)
    if args.show:
        inferencer.visualize(points, drawn, pictures, image=image, calib=calib, objects=objects)
        for out in pictures:
            print(f'picture: {out}')
    if args.html:
        files = points.values() if multi else [points]
        title = ' + '.join(os.path.basename(f) for f in files)
        inferencer.to_html(
            points, drawn, args.html, title=title, objects=objects, calib=calib if multi else None
        )
        print(f'page: {args.html}')


#: Columns of the box table after the class and the score: the sensor-frame box.
BOX_COLUMNS = ('x', 'y', 'z', 'l', 'w', 'h', 'yaw')


def format_score(score: float) -> str:
    """A score with 4 decimals, cut (not rounded): it never reads as reaching a threshold.

    0.0975 prints 0.0975, 0.09996 prints 0.0999 (a 1e-7 tolerance keeps float32 values such as
    0.7 at 0.7000).
    """
    return f'{math.floor(float(score) * 1e4 + 1e-3) / 1e4:.4f}'


def box_table(result: dict) -> List[str]:
    """The printed lines of one result: a title, a header and one row per box."""
    prompt = result['prompt']
    title = repr(prompt) if prompt is not None else '(no prompt)'
    lines = [f'{title}: {len(result["scores_3d"])} boxes']
    if 'sensors_used' in result:  # a multi-sensor model
        used = ', '.join(result['sensors_used']) or 'none (no point in range)'
        lines.append(f'  sensors used: {used}')
    if result['scores_3d']:
        header = f'  {"class":<10} {"score":>6}  ' + ' '.join(f'{c:>7}' for c in BOX_COLUMNS)
        lines.append(header + '   (sensor frame: bottom centre x y z, size l w h in m, yaw rad)')
    for box, score, name in zip(result['bboxes_3d'], result['scores_3d'], result['label_names']):
        lines.append(f'  {name:<10} {format_score(score)}  ' + ' '.join(f'{v:7.2f}' for v in box))
    return lines


def _picture_paths(show: str, num_prompts: int) -> List[str]:
    """The PNG files ``--show OUT`` writes: ``OUT.png``, then ``OUT_<k>.png`` for prompt k."""
    stem, ext = os.path.splitext(show)
    if not ext:
        ext = '.png'  # what matplotlib appends; named so that the printed path is the real one
    elif ext.lower() != '.png':
        raise ValueError(f'--show {show}: pictures are PNG files; give a name ending in .png')
    return [f'{stem}{ext}' if k == 0 else f'{stem}_{k}{ext}' for k in range(num_prompts)]
