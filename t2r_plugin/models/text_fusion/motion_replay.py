"""A replay of past training prompts' motion pairs, for the heatmap prior's motion read-out.

At the demo's batch of 4 prompts a gradient step of the prior's motion read-out sees a handful
of (referent, distractor) pairs, where a logistic regression on the same channels is fitted
on all of them at once (``benchmarks/motion_ranking.py``'s ceilings). The read-out's inputs
are fixed (the radar motion map at the objects' centre cells, the prompt's words, the prompt
vector), so past pairs stay valid inputs: this module
keeps the last ``capacity`` pairs of the training steps (the referents of each prompt against
the distractors the data hands it), and every step the prior's motion term is also ranked on
``batch`` of them drawn at random (``PromptHeatmapPrior.motion_replay_loss``). Its buffers are
not saved in checkpoints: a training run's replay, not a model's.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor, nn

__all__ = ['MotionReplay']

#: What a stored pair holds (buffers of the same names, one row per pair).
FIELDS = (
    'words',
    'word_mask',
    'prompt',
    'referent',
    'distractor',
    'referent_label',
    'distractor_label',
)


class MotionReplay(nn.Module):
    """A ring buffer of ``(prompt, referent cell, distractor cell)`` motion pairs.

    Args:
        channels (int): Values ``M`` per stored cell (its motion channels; with the prior's
            ``motion_replay=dict(place=True)`` its position encoding after them).
        token_channels (int): Width ``T`` of the prior's prompt vector.
        capacity (int): Pairs kept (the oldest are overwritten).
        max_words (int): Hashed words kept per prompt (the first ones).
        pairs_per_prompt (int): At most this many pairs of one prompt are added per step (a
            random subset): a prompt with many distractors does not flood the buffer.
        same_class (bool): Keep only the pairs whose distractor is of the referent's class:
            the motion term has to rank a class's objects by their motion, while the other
            terms tell the classes apart (pairs across classes would ask the motion term for
            the class too).
    """

    def __init__(
        self,
        channels: int,
        token_channels: int,
        capacity: int = 4096,
        max_words: int = 32,
        pairs_per_prompt: int = 16,
        same_class: bool = True,
    ) -> None:
        super().__init__()
        if capacity < 1 or max_words < 1 or pairs_per_prompt < 1:
            raise ValueError(
                f'MotionReplay: capacity, max_words and pairs_per_prompt must be positive, got '
                f'{capacity}, {max_words}, {pairs_per_prompt}'
            )
        self.capacity = int(capacity)
        self.max_words = int(max_words)
        self.pairs_per_prompt = int(pairs_per_prompt)
        self.same_class = bool(same_class)
        for name, shape, dtype in (
            ('words', (capacity, max_words), torch.long),
            ('word_mask', (capacity, max_words), torch.bool),
            ('prompt', (capacity, token_channels), torch.float32),
            ('referent', (capacity, channels), torch.float32),
            ('distractor', (capacity, channels), torch.float32),
            ('referent_label', (capacity,), torch.long),
            ('distractor_label', (capacity,), torch.long),
        ):
            self.register_buffer(name, torch.zeros(shape, dtype=dtype), persistent=False)
        self.register_buffer('count', torch.zeros((), dtype=torch.long), persistent=False)
        self.register_buffer('cursor', torch.zeros((), dtype=torch.long), persistent=False)

    def __len__(self) -> int:
        return int(self.count)

    @torch.no_grad()
    def add(
        self,
        word_ids: Sequence[Sequence[int]],
        prompts: Tensor,
        referents: Sequence[Tensor],
        distractors: Sequence[Tensor],
        referent_labels: Sequence[Tensor],
        distractor_labels: Sequence[Tensor],
    ) -> int:
        """Add every prompt's (referent, distractor) pairs; returns how many were added.

        Args:
            word_ids: Per prompt its hashed word ids.
            prompts: ``(B, T)`` the prompt vectors (stored detached).
            referents: Per prompt ``(R_k, M)`` motion channels at its referents' cells.
            distractors: Per prompt ``(D_k, M)`` at its distractors' cells.
            referent_labels: Per prompt ``(R_k,)`` class indices of the referents.
            distractor_labels: Per prompt ``(D_k,)`` of the distractors.
        """
        added = 0
        for k, ids in enumerate(word_ids):
            ref, dis = referents[k], distractors[k]
            if not len(ref) or not len(dis):
                continue
            pairs = torch.cartesian_prod(
                torch.arange(len(ref), device=ref.device), torch.arange(len(dis), device=ref.device)
            )
            if self.same_class:
                ref_label, dis_label = referent_labels[k], distractor_labels[k]
                pairs = pairs[ref_label[pairs[:, 0]] == dis_label[pairs[:, 1]]]
            if not len(pairs):
                continue
            if len(pairs) > self.pairs_per_prompt:
                pairs = pairs[
                    torch.randperm(len(pairs), device=ref.device)[: self.pairs_per_prompt]
                ]
            n = len(pairs)
            slots = (self.cursor + torch.arange(n, device=self.cursor.device)) % self.capacity
            kept = list(ids)[: self.max_words]
            words = torch.zeros(self.max_words, dtype=torch.long, device=self.words.device)
            mask = torch.zeros(self.max_words, dtype=torch.bool, device=self.words.device)
            if kept:
                words[: len(kept)] = torch.as_tensor(kept, device=words.device)
                mask[: len(kept)] = True
            self.words[slots] = words
            self.word_mask[slots] = mask
            self.prompt[slots] = prompts[k].detach().float().to(self.prompt.device)
            self.referent[slots] = ref[pairs[:, 0]].float().to(self.referent.device)
            self.distractor[slots] = dis[pairs[:, 1]].float().to(self.distractor.device)
            self.referent_label[slots] = referent_labels[k][pairs[:, 0]].to(self.words.device)
            self.distractor_label[slots] = distractor_labels[k][pairs[:, 1]].to(self.words.device)
            self.cursor.copy_((self.cursor + n) % self.capacity)
            self.count.copy_(torch.clamp(self.count + n, max=self.capacity))
            added += n
        return added

    def sample(self, batch: int) -> dict:
        """``batch`` stored pairs drawn uniformly with replacement.

        Returns ``words``, ``word_mask``, ``prompt``, ``referent``, ``distractor`` and their
        labels (an empty dict when none is stored).
        """
        if not len(self):
            return {}
        index = torch.randint(len(self), (batch,), device=self.words.device)
        return {name: getattr(self, name)[index] for name in FIELDS}
