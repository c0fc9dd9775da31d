"""``t2r eval``: VoD-exact AP / AOS of KITTI label folders (no torch, no mmdet3d)."""

from __future__ import annotations

import argparse
import os.path as osp

from t2r_plugin.errors import InvalidInputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``eval`` subcommand to ``sub``."""
    p = sub.add_parser('eval', help='VoD-exact AP/AOS of KITTI label folders')
    p.add_argument('--gt-labels', required=True, help='folder of ground-truth label_2 files')
    p.add_argument('--pred-labels', required=True, help='folder of predicted label files')
    p.add_argument('--json', default=None, help='write every figure to this JSON file')
    p.add_argument(
        '--devkit',
        choices=('repository', 'pypi-1.0.3'),
        default='repository',
        help='which VoD devkit to reproduce: its repository (default) or the PyPI vod-tudelft '
        "1.0.3, which adds +0.01 to detections' yaw and image boxes (docs/evaluation.md)",
    )
    p.set_defaults(func=run)


def check_label_folders(gt_dir: str, pred_dir: str) -> None:
    """Refuse one folder given as both ground truth and predictions (a mix-up, never useful).

    Raises:
        InvalidInputError: The two paths are the same folder (also through links).
    """
    if osp.isdir(gt_dir) and osp.isdir(pred_dir) and osp.samefile(gt_dir, pred_dir):
        raise InvalidInputError(
            f'{pred_dir}: --pred-labels is the ground-truth folder {gt_dir}; give the folder of '
            f'predicted label files'
        )


def run(args: argparse.Namespace) -> int:
    """Evaluate the folders, print the table and optionally write the figures as JSON.

    The ``--json`` path is checked before the evaluation and written atomically.
    """
    from t2r_plugin.evaluation.functional.vod_eval import evaluate_label_folders, format_table
    from t2r_plugin.io.outputs import atomic_write_json, check_output_file

    check_label_folders(args.gt_labels, args.pred_labels)
    if args.json:
        check_output_file(args.json, '--json file')
    results = evaluate_label_folders(args.gt_labels, args.pred_labels, devkit=args.devkit)
    print(format_table(results))
    if args.json:
        atomic_write_json(args.json, results)
    return 0
