"""``t2r demo``: synthetic data -> T-RadarNet and a text-blind twin -> metrics -> pictures."""

from __future__ import annotations

import argparse

from t2r_plugin.cli.stack import load_stack


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand to ``sub``."""
    p = sub.add_parser(
        'demo',
        help='synthetic data -> train T-RadarNet and a text-blind twin -> evaluate -> BEV pictures',
    )
    p.add_argument('--out', default='outputs/demo', help='output folder')
    p.add_argument('--frames', type=int, default=None, help='synthetic frames to generate')
    p.add_argument('--iters', type=int, default=None, help='training iterations per model')
    p.add_argument('--quick', action='store_true', help='smoke run of about a minute')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument(
        '--fusion',
        choices=('ggf', 'pgf', 'ggf-php', 'ggf-php-replay'),
        default='ggf',
        help="T-RadarNet's text conditioning: the paper's GGF, Place-Gated Fusion, GGF plus "
        'the Prompt Heatmap Prior on the head, or that prior with its motion encoder, the '
        'replay of place and motion and every object as a distractor (issue 26)',
    )
    p.add_argument(
        '--prompt-sampling',
        choices=('random', 'contrastive'),
        default='random',
        help='the synthetic prompts (t2r synth --prompt-sampling)',
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the whole demo (see :mod:`t2r_plugin.demo`)."""
    load_stack()
    from t2r_plugin.demo import run_demo

    run_demo(
        args.out,
        frames=args.frames,
        iters=args.iters,
        quick=args.quick,
        seed=args.seed,
        fusion=args.fusion,
        prompt_sampling=args.prompt_sampling,
    )
    return 0
