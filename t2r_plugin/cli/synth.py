"""``t2r synth``: write a synthetic dataset in the Talk2Radar / VoD release layout."""

from __future__ import annotations

import argparse
import json

#: The sensor folders ``t2r synth`` can write (the release's five names).
SENSORS = ('radar', 'radar_3_scans', 'radar_5frames', 'radar_5_scans', 'lidar')


def _sensor_list(text: str) -> list:
    names = [n.strip() for n in text.split(',') if n.strip()]
    bad = [n for n in names if n not in SENSORS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f'expected comma-separated sensor folders out of {", ".join(SENSORS)}, got {text!r}'
        )
    return names


#: Entries of a folder that ``t2r synth --overwrite`` may replace: a dataset it wrote.
SYNTH_MARKERS = (
    'prompts.jsonl',
    'ImageSets',
    'radar',
    'radar_3_scans',
    'radar_5frames',
    'radar_5_scans',
    'lidar',
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``synth`` subcommand to ``sub``."""
    p = sub.add_parser(
        'synth',
        help='write a synthetic dataset in the Talk2Radar/VoD release layout',
        description='Write synthetic frames as the release lays them out: each sensor folder '
        'with its ImageSets/, training/ (labelled) and testing/ (no label_2), plus '
        'prompts.jsonl with several prompts per frame.',
    )
    p.add_argument('--out', required=True, help='output dataset root')
    p.add_argument('--frames', type=int, default=200, help='number of frames')
    p.add_argument('--seed', type=int, default=0)
    sensors = p.add_mutually_exclusive_group()
    sensors.add_argument('--sensor', default='radar_5frames', choices=SENSORS)
    sensors.add_argument(
        '--sensors',
        type=_sensor_list,
        default=None,
        metavar='A,B,...',
        help='several sensor folders of the same scenes, e.g. lidar,radar,radar_5frames',
    )
    p.add_argument(
        '--root-imagesets',
        action='store_true',
        help='also write the split files to OUT/ImageSets/ (the release has them in each '
        'sensor folder; the converter reads both places)',
    )
    p.add_argument(
        '--no-prompts',
        action='store_true',
        help='the View-of-Delft layout for 3D detection: label_2 with every object, no prompt/ '
        'folder and no prompts.jsonl (the same scenes as with prompts for the same seed)',
    )
    p.add_argument(
        '--prompt-sampling',
        choices=('random', 'contrastive'),
        default='random',
        help='random: queries built around random objects (most can be answered by the class '
        'alone); contrastive: queries whose every constraint excludes an object of the class, '
        'each with its counterfactuals (left/right, approaching/moving away, ...) in the same '
        'frame, then random ones',
    )
    p.add_argument(
        '--overwrite',
        action='store_true',
        help='replace an existing dataset at OUT as a whole (written beside it, then swapped '
        'in); without it a non-empty OUT is refused',
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Generate the dataset and print its summary as JSON.

    The dataset is written into a new folder beside ``--out`` and renamed to it when complete:
    a failed run leaves ``--out`` as it was. A non-empty ``--out`` is refused unless
    ``--overwrite`` (then replaced whole, never mixed with the new files).
    """
    from t2r_plugin.datasets.synthetic import generate_dataset
    from t2r_plugin.io.outputs import check_replaceable_dir, replace_dir, replace_prefix

    out = check_replaceable_dir(args.out, args.overwrite, SYNTH_MARKERS, 'synthetic dataset')
    with replace_dir(out) as tmp:
        summary = generate_dataset(
            tmp,
            num_frames=args.frames,
            seed=args.seed,
            sensor=args.sensor,
            sensors=args.sensors,
            root_imagesets=args.root_imagesets,
            prompts=not args.no_prompts,
            prompt_sampling=args.prompt_sampling,
        )
    summary = replace_prefix(summary, tmp, out)
    print(json.dumps(summary, indent=2))
    return 0
