"""Distractors: the objects of a prompt's frame that the prompt does *not* refer to.

A Talk2Radar sample holds only its prompt's referents. The objects the prompt must leave out
("the car on the right" when "the car on the left" is asked) are where a text-conditioned
detector fails: the heatmap focal loss weighs a missed negative at a car about a hundred times
less than a missed positive (at a score of 0.2, (1 - 0.2)^2 log 0.2 against 0.2^2 log 0.8), so
a model that answers every car of the asked class is hardly penalised. A frame's other prompts
name some of those objects: :func:`frame_distractors` collects, per sample, the referents of
the frame's other prompts that this prompt leaves out, and ``Talk2RadarDataset(
frame_distractors=True)`` carries them through the training pipeline beside the referents,
with labels :func:`distractor_label` (negative, so every augmentation moves and filters them
with the referents and no stock head can mistake them for targets).
:class:`~t2r_plugin.models.detectors.TextConditioned3DDetector` takes them out of the ground
truth before the head's loss (:func:`split_distractors`) and scores them in its referent loss.
"""

from __future__ import annotations

from typing import Dict, Hashable, List, Optional, Sequence, Tuple

import numpy as np

__all__ = [
    'count_referents',
    'distractor_class',
    'distractor_label',
    'frame_distractors',
    'split_distractors',
]


def distractor_label(label):
    """Training label of a distractor of class ``label``: ``-2 - label`` (-1 means "no class")."""
    return -2 - label


def distractor_class(label):
    """The class of a distractor label (inverse of :func:`distractor_label`)."""
    return -2 - label


def _object_key(instance: dict) -> Tuple[Hashable, ...]:
    """One object of a frame, as every prompt's label line writes it (class and 3D box)."""
    box = tuple(round(float(v), 3) for v in instance['bbox_3d'])
    return (instance.get('name'),) + box


def frame_distractors(
    samples: Sequence[dict],
    frame_objects: Optional[Dict[Hashable, Sequence[dict]]] = None,
    tolerance: float = 0.5,
) -> List[List[dict]]:
    """Per sample, the objects of its frame that it does not refer to.

    Args:
        samples: Info-file samples (``frame_id``, ``instances`` with ``name`` and ``bbox_3d``:
            camera-frame location first, m).
        frame_objects: Optional further objects per ``frame_id`` (e.g. every ``label_2``
            object of a VoD info file of the same frames).
        tolerance: An object of the sample's class within this distance (m) of one of its
            referents is that referent (another annotation of the same object), not a
            distractor.

    Returns:
        One list per sample, in order: the referents of the frame's other samples and the
        frame's ``frame_objects`` (each object once), less this sample's referents.
    """
    frames: Dict[Hashable, Dict[Tuple, dict]] = {}
    for fid, objects in (frame_objects or {}).items():
        pool = frames.setdefault(fid, {})
        for inst in objects:
            pool.setdefault(_object_key(inst), inst)
    for s in samples:
        pool = frames.setdefault(s.get('frame_id'), {})
        for inst in s.get('instances') or ():
            pool.setdefault(_object_key(inst), inst)
    out = []
    for s in samples:
        own = s.get('instances') or ()
        out.append(
            [
                inst
                for inst in frames[s.get('frame_id')].values()
                if not any(_same_object(inst, ref, tolerance) for ref in own)
            ]
        )
    return out


def _same_object(a: dict, b: dict, tolerance: float) -> bool:
    """Same class and locations within ``tolerance`` metres."""
    if a.get('name') != b.get('name'):
        return False
    return float(np.hypot(*np.subtract(a['bbox_3d'][:3:2], b['bbox_3d'][:3:2]))) <= tolerance


def split_distractors(gt_instances_3d):
    """``(referents, distractors)`` of a sample's ground truth (``InstanceData``).

    The referents are the instances with a class label (>= 0); the distractors those with a
    :func:`distractor_label`, returned with their class labels restored. A ground truth without
    distractors is returned as it is, with an empty second part.
    """
    labels = gt_instances_3d.labels_3d
    is_distractor = labels <= -2
    if not bool(is_distractor.any()):
        return gt_instances_3d, gt_instances_3d[is_distractor]
    distractors = gt_instances_3d[is_distractor]
    distractors.labels_3d = distractor_class(distractors.labels_3d)
    return gt_instances_3d[~is_distractor], distractors


def count_referents(labels: np.ndarray) -> int:
    """Number of referents (labels >= 0) among a sample's training labels."""
    return int((np.asarray(labels) >= 0).sum())
