"""A motion read-out fitted in closed form: per word, a linear discriminant of the motion map.

The prompt heatmap prior reads the radar motion map (:func:`~t2r_plugin.models.layers.
radar_motion.radar_motion_map`, ``M`` channels per BEV cell) through coefficients it learns by
gradient descent; a word's own row learns only from the prompts that hold it. At the demo's
budget that read-out ranked a frame's "approaching" referents above the class's other objects
in 72 % of pairs, while this module fed with the *same training prompts'* referents and
distractors (their motion channels at the objects' centre cells) ranks 93 % right
(``benchmarks/motion_ranking.py``, docs/prompt_following.md): the channels and the labels are
there, the gradient steps are too few.

This module keeps, per hashed word (the prior's ``word_buckets``), running sums of the motion
channels at the centre cells of the referents and of the distractors of the training prompts
that hold the word, and over all of those cells the channels' mean and covariance. Its direction
for a word is Fisher's linear discriminant in standardised channels,

    a_w = (R + ridge I)^-1 (m_w+ - m_w-) * n_w / (n_w + shrinkage),   n_w = n+ n- / (n+ + n-),

``R`` the channels' correlation, ``m_w±`` the standardised means at the word's referents and
distractors; a prompt's direction is the sum over its words (a word the referents and the
distractors share the motion of, "the", "cars", adds about nothing), each word's discriminant
passing through the midpoint of its two means (the log-odds of equal priors), and the score of
a cell is ``log σ`` of the prompt's log-odds there (at most 0: a road cell's channels far
beyond the referents' fit no better than a referent). The statistics are buffers
(saved in checkpoints, used as they are in eval) and have no gradient: the prior learns only how
much of the score to add (its coefficient layer ``w_discriminant``). Under distributed data
parallel the buffers are rank 0's (``broadcast_buffers``).
"""

from __future__ import annotations

from typing import Sequence, Tuple

import torch
from torch import Tensor, nn
from torch.nn import functional as F

__all__ = ['WordMotionDiscriminant']


class WordMotionDiscriminant(nn.Module):
    """Running per-word statistics of the motion channels and their discriminant directions.

    Args:
        num_words (int): Hashed word buckets (the prior's ``word_buckets``).
        num_channels (int): Motion channels ``M``.
        shrinkage (float): Effective pair count at which a word's mean difference counts half
            (a rare word's difference is mostly noise).
        ridge (float): Added to the correlation's diagonal (channels are strongly correlated).

    Raises:
        ValueError: Non-positive sizes or a negative shrinkage or ridge.
    """

    def __init__(
        self, num_words: int, num_channels: int, shrinkage: float = 5.0, ridge: float = 0.1
    ) -> None:
        super().__init__()
        if num_words < 1 or num_channels < 1 or shrinkage < 0 or ridge < 0:
            raise ValueError(
                f'WordMotionDiscriminant: num_words and num_channels must be positive and '
                f'shrinkage and ridge >= 0, got {num_words}, {num_channels}, {shrinkage}, {ridge}'
            )
        self.shrinkage = float(shrinkage)
        self.ridge = float(ridge)
        m = num_channels
        # float64: sums over tens of thousands of cells of values up to ~10 m/s
        opts = dict(dtype=torch.float64)
        self.register_buffer('referent_sum', torch.zeros(num_words, m, **opts))
        self.register_buffer('referent_count', torch.zeros(num_words, **opts))
        self.register_buffer('distractor_sum', torch.zeros(num_words, m, **opts))
        self.register_buffer('distractor_count', torch.zeros(num_words, **opts))
        self.register_buffer('cell_sum', torch.zeros(m, **opts))
        self.register_buffer('cell_outer', torch.zeros(m, m, **opts))
        self.register_buffer('cell_count', torch.zeros((), **opts))

    @torch.no_grad()
    def observe(
        self,
        word_ids: Sequence[Sequence[int]],
        referents: Sequence[Tensor],
        distractors: Sequence[Tensor],
    ) -> None:
        """Add one batch of training samples to the statistics.

        Args:
            word_ids: Per sample its prompt's word bucket ids (a word counted once).
            referents: Per sample ``(R_i, M)`` the motion channels at its referents' cells.
            distractors: Per sample ``(D_i, M)`` the same at its distractors' cells.
        """
        for ids, ref, dis in zip(word_ids, referents, distractors, strict=True):
            cells = torch.cat([ref, dis]).to(self.cell_sum)
            if not len(cells):
                continue
            self.cell_sum += cells.sum(0)
            self.cell_outer += cells.T @ cells
            self.cell_count += len(cells)
            rows = self._rows(ids)
            if len(ref):
                self.referent_sum[rows] += ref.to(self.cell_sum).sum(0)
                self.referent_count[rows] += len(ref)
            if len(dis):
                self.distractor_sum[rows] += dis.to(self.cell_sum).sum(0)
                self.distractor_count[rows] += len(dis)

    def _rows(self, ids: Sequence[int]) -> Tensor:
        """The distinct bucket ids of a prompt's words, as an index (a word counted once)."""
        return torch.tensor(sorted(set(int(i) for i in ids)), device=self.cell_sum.device)

    def standardisation(self) -> Tuple[Tensor, Tensor]:
        """The observed cells' mean ``(M,)`` and standard deviation ``(M,)`` (float64)."""
        n = self.cell_count.clamp(min=1.0)
        mean = self.cell_sum / n
        var = (self.cell_outer.diagonal() / n - mean**2).clamp(min=0.0)
        return mean, var.sqrt().clamp(min=1e-3)  # a constant channel: no blow-up

    def directions(self, word_ids: Sequence[Sequence[int]]) -> Tuple[Tensor, Tensor]:
        """Per prompt the sum of its words' discriminants, in standardised channels.

        Args:
            word_ids: Per prompt its word bucket ids.

        Returns:
            ``(B, M)`` directions and ``(B,)`` offsets (float64): a prompt's log-odds of a cell
            ``z`` (standardised channels) is ``d . z + c``, each word's discriminant through
            the midpoint of its referents' and distractors' means. Zeros before any
            observation and for words never observed on both sides.
        """
        m = self.cell_sum.shape[0]
        device = self.cell_sum.device
        d = torch.zeros(len(word_ids), m, dtype=torch.float64, device=device)
        c = torch.zeros(len(word_ids), dtype=torch.float64, device=device)
        if self.cell_count < 2:
            return d, c
        mean, std = self.standardisation()
        n = self.cell_count
        cov = self.cell_outer / n - torch.outer(mean, mean)
        corr = cov / torch.outer(std, std)
        solve = corr + self.ridge * torch.eye(m, dtype=corr.dtype, device=device)
        for k, ids in enumerate(word_ids):
            rows = self._rows(ids)
            pos, neg = self.referent_count[rows], self.distractor_count[rows]
            seen = (pos > 0) & (neg > 0)
            if not seen.any():
                continue
            rows, pos, neg = rows[seen], pos[seen], neg[seen]
            ref = (self.referent_sum[rows] / pos[:, None] - mean) / std  # (W, M)
            dis = (self.distractor_sum[rows] / neg[:, None] - mean) / std
            pairs = pos * neg / (pos + neg)
            weight = pairs / (pairs + self.shrinkage)
            per_word = torch.linalg.solve(solve, (weight[:, None] * (ref - dis)).T).T
            d[k] = per_word.sum(0)
            c[k] = -(per_word * (ref + dis) / 2).sum()
        return d, c

    def score(self, motion: Tensor, word_ids: Sequence[Sequence[int]]) -> Tensor:
        """The prompts' motion fit of every cell: ``log σ`` of the discriminant's log-odds.

        Bounded above by 0: a cell whose channels lie far beyond the referents' (road returns,
        clutter) fits no better than a referent, and under a relative prior cannot become the
        prompt's best; a distractor's fit falls linearly with its log-odds.

        Args:
            motion: ``(B, M, H, W)`` the motion map of each prompt's frame.
            word_ids: Per prompt its word bucket ids.

        Returns:
            ``(B, H, W)`` in ``motion``'s dtype, <= 0 where the windows hold a radar point,
            0 where every channel is 0 (no point: no evidence either way).
        """
        d, c = self.directions(word_ids)
        mean, std = self.standardisation()
        z = (motion.double() - mean[None, :, None, None]) / std[None, :, None, None]
        logits = torch.einsum('bm,bmhw->bhw', d, z) + c[:, None, None]
        out = F.logsigmoid(logits)
        return torch.where((motion != 0).any(1), out, torch.zeros_like(out)).to(motion.dtype)
