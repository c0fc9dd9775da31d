"""``t2r stats``: the paper's dataset statistics of a release folder or of info files (light)."""

from __future__ import annotations

import argparse

SENSORS = ['radar', 'radar_3_scans', 'radar_5frames', 'radar_5_scans', 'lidar']


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``stats`` subcommand to ``sub``."""
    p = sub.add_parser(
        'stats',
        help="dataset statistics (the paper's tables and figure) of a release folder or infos",
        description='Prompts, frames, referents per prompt and by class, points per referent by '
        "class and sensor, prompt length and tags, with the paper's figures beside them; on VoD "
        'detection infos (create-data --no-prompts): frames, objects by class and points per '
        'object.',
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument('--root', help='dataset root (Talk2Radar/VoD release layout)')
    source.add_argument(
        '--infos', nargs='+', metavar='FILE', help='info files written by t2r create-data'
    )
    p.add_argument('--sensor', default='radar_5frames', choices=SENSORS, help='with --root')
    p.add_argument(
        '--manifest', default=None, help='with --root: JSONL manifest (as for create-data)'
    )
    p.add_argument(
        '--point-sensors',
        nargs='+',
        choices=SENSORS,
        default=None,
        help='sensor folders to count referent points in (default: every one present; for '
        'infos of create-data --sensors, their sensors)',
    )
    p.add_argument(
        '--no-points',
        action='store_true',
        help='skip the points per referent (no point files read)',
    )
    p.add_argument('--json', default=None, metavar='FILE', help='write the statistics as JSON')
    p.add_argument('--png', default=None, metavar='FILE', help='write the distributions as PNG')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compute, print and write the statistics."""
    from t2r_plugin.io.outputs import atomic_write_json, check_output_file
    from t2r_plugin.stats import (
        dataset_statistics,
        format_tables,
        plot_statistics,
        samples_from_infos,
        samples_from_root,
    )

    for path, what in ((args.json, '--json file'), (args.png, '--png file')):
        if path:
            check_output_file(path, what)  # before reading thousands of point files
    if args.root is not None:
        splits, data_root = samples_from_root(args.root, args.sensor, args.manifest)
        sensor = args.sensor
    else:
        splits, data_root, sensor = samples_from_infos(args.infos)
        samples = [s for data_list in splits.values() for s in data_list]
        if args.png and samples and all('prompt' not in s for s in samples):
            from t2r_plugin.errors import InvalidInputError

            raise InvalidInputError(
                f'{args.png}: --png draws the Talk2Radar prompt distributions; VoD detection '
                'infos have no prompts (leave out --png)'
            )
    stats = dataset_statistics(
        splits, data_root, sensor, sensors=args.point_sensors, count_points=not args.no_points
    )
    print(format_tables(stats))
    if args.json:
        atomic_write_json(args.json, stats)
        print(f'json: {args.json}')
    if args.png:
        print(f'png: {plot_statistics(stats, args.png)}')
    return 0
