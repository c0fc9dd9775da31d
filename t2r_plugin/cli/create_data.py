"""``t2r create-data``: convert a Talk2Radar / VoD release folder to mmdet3d info files."""

from __future__ import annotations

import argparse

#: The sensor folder names of the release (VoD's four and Talk2Radar's ``radar_5frames``).
SENSORS = ('radar', 'radar_3_scans', 'radar_5frames', 'radar_5_scans', 'lidar')


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``create-data`` subcommand to ``sub``."""
    p = sub.add_parser(
        'create-data',
        help='convert a Talk2Radar/VoD release folder to mmdet3d info files',
        description='Convert one sensor folder of the VoD / Talk2Radar release '
        '(ROOT/<sensor>/ImageSets, training/, testing/) to talk2radar_infos_{train,val,test}.pkl. '
        'Split files are read from ROOT/<sensor>/ImageSets/, else ROOT/ImageSets/; the test '
        'split from testing/ (prompts, no labels). --no-prompts: the VoD release as it is, '
        'to vod_infos_{train,val,test}.pkl. --sensors A,B: several sensor folders of the same '
        "frames in one set of info files (every sensor's points and calibration per sample).",
    )
    p.add_argument(
        '--root',
        default=None,
        help='dataset root (holding the sensor folders) or one sensor folder itself '
        '(required unless --dataset talk2car)',
    )
    p.add_argument(
        '--sensor',
        default=None,
        choices=SENSORS,
        help='sensor folder to convert (default: the name of the folder given as --root, '
        'else radar_5frames)',
    )
    p.add_argument(
        '--sensors',
        default=None,
        help='several sensor folders of the same frames, comma-separated (e.g. '
        "radar_5frames,lidar): one sample per (frame, prompt) with every sensor's points and "
        'calibration, boxes in the --reference-sensor frame (instead of --sensor)',
    )
    p.add_argument(
        '--reference-sensor',
        default=None,
        choices=SENSORS,
        help='with --sensors: the sensor whose frame the boxes are in (default: lidar when '
        'converted, else the first)',
    )
    p.add_argument(
        '--out', required=True, help='folder for talk2radar_infos_{split}.pkl (vod_infos_...)'
    )
    p.add_argument(
        '--manifest',
        default=None,
        help='JSONL manifest with several prompts per frame (default: prompts.jsonl of the '
        'sensor folder or of the root if present, else the one-prompt-per-frame release layout)',
    )
    p.add_argument(
        '--no-prompts',
        action='store_true',
        help='convert the VoD release as it is, for 3D detection: one sample per frame with '
        'every label_2 object (other classes kept as ignored), no prompt/ folder needed; '
        'writes vod_infos_{split}.pkl (VoDDataset, VoDMetric)',
    )
    p.add_argument(
        '--format',
        default='pkl',
        choices=['pkl', 'json'],
        help="info file format: pkl (mmdet3d's usual) or json (the same content as plain data: "
        'nothing in it can execute; every reader accepts both)',
    )
    p.add_argument(
        '--max-points',
        type=int,
        default=None,
        metavar='N',
        help='refuse a point file of more points than this (default 5,000,000; checked from '
        'the file size before reading)',
    )
    talk2car = p.add_argument_group(
        'Talk2Car (--dataset talk2car)',
        'commands on nuScenes: one sample per command of {train,val,test}_commands.json, '
        'written to talk2car_infos_{split}.pkl (docs/talk2car.md)',
    )
    talk2car.add_argument(
        '--dataset',
        default='talk2radar',
        choices=['talk2radar', 'talk2car'],
        help='what --root / --nuscenes-root holds (default: talk2radar)',
    )
    talk2car.add_argument('--nuscenes-root', default=None, help='nuScenes root (tables, samples/)')
    talk2car.add_argument(
        '--commands', default=None, help='folder of the Talk2Car {split}_commands.json files'
    )
    talk2car.add_argument(
        '--nuscenes-version', default='v1.0-trainval', help='nuScenes table version folder'
    )
    talk2car.add_argument(
        '--max-sweeps', type=int, default=10, help='earlier LiDAR sweeps per sample (default 10)'
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Convert every split found and print the written info files (nothing written: exit 2)."""
    from t2r_plugin.io.vod_release import point_limit

    with point_limit(args.max_points):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    if args.dataset == 'talk2car':
        return run_talk2car(args)
    from t2r_plugin.datasets.vod_converter import create_info_files
    from t2r_plugin.errors import InvalidInputError

    if args.root is None:
        raise InvalidInputError('--root is required (the Talk2Radar / VoD release folder)')

    if args.sensors is not None:
        from t2r_plugin.datasets.multi_sensor_converter import create_multi_sensor_info_files

        if args.sensor is not None:
            raise InvalidInputError('give --sensor or --sensors, not both')
        sensors = [s.strip() for s in args.sensors.split(',') if s.strip()]
        unknown = [s for s in sensors if s not in SENSORS]
        if unknown:
            raise InvalidInputError(
                f'--sensors: unknown sensor folder(s) {",".join(unknown)} (choose from '
                f'{",".join(SENSORS)})'
            )
        written = create_multi_sensor_info_files(
            args.root,
            sensors,
            args.out,
            reference=args.reference_sensor,
            manifest=args.manifest,
            with_prompts=not args.no_prompts,
            info_format=args.format,
            log=print,
        )
        for split, path in written.items():
            print(f'{split}: {path}')
        return 0
    if args.reference_sensor is not None:
        raise InvalidInputError('--reference-sensor needs --sensors')
    written = create_info_files(
        args.root,
        sensor=args.sensor,
        out_dir=args.out,
        manifest=args.manifest,
        with_prompts=not args.no_prompts,
        info_format=args.format,
        log=print,  # the command's own report, also when a process has mmengine loggers
    )
    for split, path in written.items():
        print(f'{split}: {path}')
    return 0


def run_talk2car(args: argparse.Namespace) -> int:
    """``t2r create-data --dataset talk2car``: convert and print the written info files.

    Args:
        args: The parsed command line (``nuscenes_root``, ``commands``, ``out``,
            ``nuscenes_version``, ``max_sweeps``, ``format``).

    Returns:
        0 (bad input raises :class:`InvalidInputError`, which the command line prints as
        one line with exit status 2).
    """
    from t2r_plugin.datasets.talk2car_converter import create_talk2car_infos
    from t2r_plugin.errors import InvalidInputError

    missing = [
        f'--{k.replace("_", "-")}' for k in ('nuscenes_root', 'commands') if not getattr(args, k)
    ]
    if missing:
        raise InvalidInputError(f'--dataset talk2car needs {" and ".join(missing)}')
    written = create_talk2car_infos(
        args.nuscenes_root,
        args.commands,
        args.out,
        version=args.nuscenes_version,
        max_sweeps=args.max_sweeps,
        info_format=getattr(args, 'format', 'pkl'),
    )
    for split, path in written.items():
        print(f'{split}: {path}')
    return 0
