"""A training sampler that keeps the prompts of one frame together in a batch.

A Talk2Radar dataset has one item per prompt; mmengine's ``DefaultSampler`` shuffles them, so
the prompts of one frame (whose referent sets differ by construction in the synthetic set,
e.g. "the cars on the left" and "the car ahead") almost never meet in one batch.
:class:`FrameGroupedSampler` shuffles the frames and yields every prompt of a frame in a row,
so a batch of 4 holds two or three prompts of one scene with different ground truth, meant to
make the gradient contrast the prompts on the same points. Measured at demo size it did not make
PGF follow the place and it lowered the EAA / DCA mAP by 8 / 12 points (fewer distinct scenes
per batch; benchmarks/README.md, prompt following), so no shipped config uses it:
``train_dataloader.sampler=dict(type='FrameGroupedSampler')`` opts in.
"""

from __future__ import annotations

import math
from typing import Dict, Iterator, List, Optional

import torch
from mmdet3d.registry import DATA_SAMPLERS
from mmengine.dist import get_dist_info, sync_random_seed
from torch.utils.data import Sampler

__all__ = ['FrameGroupedSampler', 'frame_groups']


def frame_groups(dataset) -> List[List[int]]:
    """Item indices of every frame, in order of first appearance.

    Args:
        dataset: A dataset whose ``get_data_info(i)`` has a ``frame_id`` (else
            ``sample_idx``).

    Returns:
        One list of indices per frame.

    Raises:
        KeyError: An item has neither key.
    """
    groups: Dict[object, List[int]] = {}
    for i in range(len(dataset)):
        info = dataset.get_data_info(i)
        key = info.get('frame_id', info.get('sample_idx'))
        if key is None:
            raise KeyError(
                f'{type(dataset).__name__} item {i} has no frame_id or sample_idx to group by'
            )
        groups.setdefault(key, []).append(i)
    return list(groups.values())


@DATA_SAMPLERS.register_module()
class FrameGroupedSampler(Sampler):
    """Frames in random order, the prompts of each frame one after another.

    Distributed: every rank takes a contiguous share of the epoch's order (padded by wrapping
    around to the same length on every rank), so frames stay together except at the share
    boundaries.

    Args:
        dataset: The training dataset (items with ``frame_id``).
        shuffle (bool): Shuffle frames and the prompts inside each frame every epoch.
        seed (int, optional): Base seed (None: a seed shared by the ranks).
    """

    def __init__(self, dataset, shuffle: bool = True, seed: Optional[int] = None) -> None:
        rank, world_size = get_dist_info()
        self.rank = rank
        self.world_size = world_size
        self.dataset = dataset
        self.shuffle = shuffle
        self.seed = sync_random_seed() if seed is None else seed
        self.epoch = 0
        self.groups = frame_groups(dataset)
        total = sum(len(g) for g in self.groups)
        if total == 0:
            raise ValueError(f'FrameGroupedSampler: {type(dataset).__name__} is empty')
        self.num_samples = math.ceil(total / world_size)
        self.total_size = self.num_samples * world_size

    def __iter__(self) -> Iterator[int]:
        order: List[int] = []
        if self.shuffle:
            g = torch.Generator()
            g.manual_seed(self.seed + self.epoch)
            for k in torch.randperm(len(self.groups), generator=g).tolist():
                group = self.groups[k]
                order.extend(group[j] for j in torch.randperm(len(group), generator=g).tolist())
        else:
            order = [i for group in self.groups for i in group]
        order = (order * math.ceil(self.total_size / len(order)))[: self.total_size]
        start = self.rank * self.num_samples
        return iter(order[start : start + self.num_samples])

    def __len__(self) -> int:
        return self.num_samples

    def set_epoch(self, epoch: int) -> None:
        """Shuffle differently in the next epoch (mmengine's loops call it)."""
        self.epoch = epoch
