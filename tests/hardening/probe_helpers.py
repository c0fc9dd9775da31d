"""Shared pieces of the hardening tests: model outputs for the metric, hostile files."""

from typing import List, Sequence

import numpy as np
import torch
from mmdet3d.structures import LiDARInstance3DBoxes


def metric_samples(indices: Sequence[int], boxes_per_sample: int = 1) -> List[dict]:
    """Model outputs as mmengine's evaluator passes them: a car 12 m ahead per sample."""
    out = []
    for idx in indices:
        boxes = torch.tensor([[12.0, 0.5, -1.0, 4.2, 1.8, 1.6, 0.1]] * boxes_per_sample)
        out.append(
            dict(
                sample_idx=int(idx),
                pred_instances_3d=dict(
                    bboxes_3d=LiDARInstance3DBoxes(boxes),
                    scores_3d=torch.full((boxes_per_sample,), 0.9),
                    labels_3d=torch.full((boxes_per_sample,), 2, dtype=torch.long),
                ),
            )
        )
    return out


#: One dict per probe case run in this session: surface, case, outcome, detail.
PROBE_OUTCOMES: List[dict] = []


#: The verdicts of a case: the two passing ones, then the defect classes of ``classify``.
VERDICTS = (
    'clear error',
    'documented fallback',
    'security',
    'data loss',
    'silent wrong result',
    'traceback',
    'unclear',
)


def verdict_of(klass: str, detail: str) -> str:
    """A case's verdict: its class, or for a defect the defect's class (``security`` ...)."""
    if klass != 'defect':
        return klass
    kind = detail.split(':', 1)[0].strip()
    return kind if kind in VERDICTS else 'unclear'


def probe_tally(outcomes: Sequence[dict]) -> dict:
    """Counts of the probe's outcomes: in all, by verdict (every verdict, 0 included), and
    per surface."""
    by_class: dict = {v: 0 for v in VERDICTS}
    by_surface: dict = {}
    for item in outcomes:
        verdict = item.get('verdict', item['outcome'])
        by_class[verdict] = by_class.get(verdict, 0) + 1
        surface = by_surface.setdefault(item['surface'], {})
        surface[verdict] = surface.get(verdict, 0) + 1
    return dict(cases=len(outcomes), by_class=by_class, by_surface=by_surface)


def lidar_like_points(n: int = 700, seed: int = 0) -> np.ndarray:
    """(n, 4) float32 LiDAR-like points (x, y, z, reflectance); n = 7k reads as 4k radar rows."""
    rng = np.random.default_rng(seed)
    return np.stack(
        [
            rng.uniform(2, 80, n),
            rng.uniform(-30, 30, n),
            rng.uniform(-2, 2, n),
            rng.uniform(0, 1, n),
        ],
        axis=1,
    ).astype(np.float32)
