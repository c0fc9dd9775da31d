"""Prompt Heatmap Prior (PHP): a prompt-predicted bias on the CenterPoint heatmap logits.

The CenterPoint head decides *where* an object is by its class heatmaps, and every layer before
them is translation-equivariant: nothing in GGF (one gate vector per prompt, eq. 6) can make
"on the left", "25 to 40 m away" or "approaching" raise the heatmap in one place and lower it
in another. PHP adds, per prompt, class and BEV cell, a logit bias that is linear in sets of
per-cell features, with coefficients read from the prompt::

    p          = LayerNorm(max_l MLP(token_l)) [+ Σ_w E[w]]           (B, T)   valid tokens
    bias[c]    = A_c(p) · φ(x, y) + D_c(p) · ψ(F) + b_c(p)             (B, N, H, W)
               [+ M_c(p) · μ(radar)]                                   (motion_map)
               [+ Σ_q Q_c(p + E_q[ctx_q]) · χ(n_q)]                    (quantity_buckets)
                 (each over the square root of its number of features)
    heatmap[c] = heatmap[c] + bias[c]          (suppress='below-zero': + min(bias, keep_slope bias);
                                                'below-best': + min(bias - m, 0), m the largest
                                                bias of the prompt; 'gate': + log σ(bias + g))

* ``φ`` (fixed, :func:`~t2r_plugin.models.layers.bev_position.bev_position_encoding`): x, y,
  range, azimuth and soft steps along x and y, whose differences make side and depth bands;
* ``ψ`` (learned, a 1x1 conv of the head's input): what the features hold of the object there;
* ``μ`` (fixed, :func:`~t2r_plugin.models.layers.radar_motion.radar_motion_map`): the radar's
  Doppler and scan-trail velocity around the cell ("approaching", "standing still"; with
  ``motion_map=dict(extremes=True)`` also the window's largest Doppler either way; with
  ``motion_encoder`` also a per-cell MLP's features of them, which can select a band such as
  "crossing", between standing and radial motion);
* ``χ(n)``: soft steps at each length or speed ``n`` the prompt names
  (:func:`~.quantities.prompt_quantities`) of the cell's forward distance, range, Doppler and
  trail speeds, with coefficients from the quantity's context ("between 5", "and 15").

With ``word_buckets`` every word also has coefficients of its own for ``φ`` and ``μ`` (and
every quantity context for ``χ``), added to ``A``, ``M`` and ``Q`` and not divided by the
square roots: a row learns only from the prompts that hold its word. ``shared_coefficients``
reads one set of place, motion and quantity coefficients for all classes.

The prompt vector is a max over a token MLP, not a sentence embedding: MiniLM's pooled vectors
of "the cars on the left" and "... on the right" have cosine 0.974 (FACTS §7), while the tokens
"left" and "right" differ. With ``word_buckets`` a learned table ``E`` of the prompt's (hashed)
words and word pairs is added to it: "left" gets weights of its own the first time it is seen,
while the frozen encoder's tokens carry what a word the table never saw means. The bias is
*added* to the logits, so its gradient reaches ``A``,
``D`` and ``b`` from the first step (all zero at the start: the detector starts as its text
fusion alone). Besides the gradient through the summed heatmap, the prior has a loss of its own
in training (``loss_weight``): ``σ(bias)`` alone against the referents' target heatmaps, with the
head's heatmap loss, so it learns where the prompt's referents are even while the head's own
heatmap already fits; with ``base_loss_weight`` the head's heatmap before the prior has that
loss too, so the head stays a detector of the referents on its own. It is attached to a
detector's head by ``heatmap_prior=dict(...)`` of ``TextConditioned3DDetector``.
"""

from __future__ import annotations

import math
import re
import zlib
from typing import List, Optional, Sequence, Tuple

import torch
from mmcv.cnn import ConvModule
from mmdet3d.registry import MODELS
from mmengine.model import BaseModule
from torch import Tensor, nn
from torch.nn import functional as F

from ..layers.bev_position import BEVPositionEncoder
from ..layers.radar_motion import NUM_MOTION_CHANNELS, motion_channels, radar_motion_map
from ..text_encoders import TextFeatures
from .motion_discriminant import WordMotionDiscriminant
from .motion_replay import MotionReplay
from .quantities import prompt_quantities

__all__ = ['COEFFICIENT_LAYERS', 'PromptHeatmapPrior', 'SUPPRESS_MODES', 'hashed_word_ids']

#: ``suppress`` options of :class:`PromptHeatmapPrior` (None: the additive bias).
SUPPRESS_MODES = (None, 'below-zero', 'below-best', 'gate')
#: The layers whose outputs make the bias (zero at init: the bias is 0 at every cell; with all
#: of them zero a trained prior adds nothing, `benchmarks/prior_ablation.py`).
COEFFICIENT_LAYERS = (
    'w_place',
    'w_content',
    'w_bias',
    'w_motion',
    'w_discriminant',
    'w_quantity',
    'word_coefficients',
    'quantity_coefficients',
)

_WORD = re.compile(r'[a-z]+|\d+(?:\.\d+)?')


def hashed_word_ids(prompt: str, num_buckets: int) -> List[int]:
    """Bucket ids of a prompt's lower-cased words and word pairs (CRC-32, stable everywhere).

    Args:
        prompt: The prompt.
        num_buckets: Table size.

    Returns:
        One id per word and per pair of neighbouring words ("between 5", "5 and", ...), in
        ``[0, num_buckets)``; ``[0]`` for a prompt without a word.
    """
    words = _WORD.findall(prompt.lower())
    grams = words + [f'{a} {b}' for a, b in zip(words, words[1:])]
    return [zlib.crc32(g.encode()) % num_buckets for g in grams] or [0]


@MODELS.register_module()
class PromptHeatmapPrior(BaseModule):
    """A prompt-predicted logit bias over classes and BEV cells.

    Args:
        in_channels (int): Channels ``C`` of the head's input feature map.
        text_channels (int): Token width ``C_t`` of the text encoder.
        num_classes (int): Heatmap channels ``N`` (all tasks of the head, in order).
        point_cloud_range (Sequence[float]): ``[x0, y0, z0, x1, y1, z1]`` (m) the head's map
            covers.
        token_channels (int): Width ``T`` of the token MLP (the prompt vector).
        content_channels (int): Width ``P`` of the feature projection ``ψ``.
        x_step (float): Spacing of the position encoding's soft steps along x (m).
        y_step (float): The same along y (m).
        word_buckets (int): Size of a learned table of the prompt's words and word pairs
            (hashed, :func:`hashed_word_ids`), summed into the prompt vector: a word such as
            "left" gets weights of its own from its first occurrence; 0: tokens only.
        quantity_buckets (int): Size of a learned table of the contexts of the prompt's lengths
            and speeds (:func:`~.quantities.prompt_quantities`: "between 5", "and 15",
            "faster than"); each quantity ``n`` then adds a bias linear in soft steps at ``n``
            of the cell's forward distance and range (and, with ``motion_map``, of its Doppler
            and trail speeds), with coefficients read from its context plus the prompt
            vector: "between 10 and 20 m" and "5 to 15 m" are the same two bounds at other
            values. 0: no quantities.
        max_quantities (int): Quantities read per prompt (the first ones).
        length_softness (float): Width (m) of the soft steps of lengths.
        speed_softness (float): Width (m/s) of the soft steps of speeds.
        motion_map (dict, optional): Keyword arguments of
            :func:`~t2r_plugin.models.layers.radar_motion.radar_motion_map` (``velocity_column``,
            ``time_column``, ``scan_period``, ``kernel``, ``velocity_scale``) plus
            ``points_key``, the entry of the detector's inputs with the radar points (default
            ``'points'``; ``'points_<sensor>'`` in a multi-sensor detector): the per-cell
            Doppler and trail velocity of the radar, a further set of per-cell features with
            coefficients read from the prompt ("approaching", "standing still"). None: off.
        standardize_motion (bool): With ``motion_map``, the motion term reads the channels
            standardised over the cells whose windows hold a radar point (their mean and
            variance per channel: the batch's in training, running ones in eval, as
            ``nn.BatchNorm1d(affine=False)``; empty cells stay 0). The raw channels differ in
            scale and offset (a point count beside velocities in m/s, all of them positive at
            every object) and are strongly correlated; a logistic regression on the
            standardised channels ranks a frame's motion referents far better than the
            trained prior (``benchmarks/motion_ranking.py``). The quantity steps read the raw
            channels in m/s. False: the raw channels.
        motion_discriminant (dict, optional): With ``motion_map`` and ``word_buckets``, a
            further motion term fitted in closed form (:class:`~t2r_plugin.models.text_fusion.
            motion_discriminant.WordMotionDiscriminant`, options ``shrinkage`` and ``ridge``):
            per word, Fisher's discriminant of the motion channels at the training prompts'
            referents against their distractors, kept as running statistics (buffers) that
            ``TextConditioned3DDetector`` adds every training step (the distractors from
            ``Talk2RadarDataset(frame_distractors=True)``); the prompt's log-odds are the sum
            over its words, the score ``log σ`` of them (at most 0), and ``w_discriminant(p)``
            how many logits per unit of the score it adds (its constant starts at
            ``scale_init``, default 1; the score is 0 before the first observation). Fed with
            the demo's training prompts it ranks a frame's motion referents over the class's
            other objects in 93 / 95 / 75 / 83 % of pairs (approaching / moving away / crossing
            / stationary), the gradient-trained read-out of the 3 x 3 / 7 x 7 form in 72 / 85 /
            70 / 86 % (``benchmarks/motion_ranking.py``). None: off.
        motion_encoder (dict, optional): With ``motion_map``, ``dict(hidden=32, features=16)``:
            a per-cell MLP (two 1x1 convolutions, ``hidden`` ReLU units) of the motion
            channels standardised over the cells with points, whose ``features`` outputs (0
            where no radar point) the motion term reads beside the channels, with
            coefficients from the prompt as theirs. "Crossing" lies between "stationary" and
            "approaching" / "moving away" on each Doppler magnitude channel (some radial velocity,
            less than a radial mover's), a band that no linear read-out of the channels
            selects: on the demo's frames a one-hidden-layer network on the 3 x 3 / 7 x 7
            channels tells a class's crossing objects from its others far better than a
            logistic regression on them (``benchmarks/motion_ranking.py``, ``mlp ceiling``).
            Trained by the prior's losses. None: off.
        motion_replay (dict, optional): With ``motion_map``, ``dict(capacity=4096, batch=64,
            loss_weight=1.0, pairs_per_prompt=16, max_words=32)``: the detector keeps the
            last ``capacity`` (referent, distractor) pairs of the training prompts' motion
            channels at the objects' centre cells (:class:`~t2r_plugin.models.text_fusion.
            motion_replay.MotionReplay`, with the prompt's words and its prompt vector), and
            every step adds ``loss_prior_motion_replay``: ``loss_weight`` times the mean of
            ``softplus(s_d - s_r)`` over ``batch`` of them drawn at random, ``s`` the motion
            term alone at the cell (its coefficients from the stored prompt, the encoder's
            features with their running statistics). The motion read-out then learns from
            ``batch`` pairs a step, not from the handful of a batch's prompts. With
            ``place=True`` the pairs also keep the position encoding ``φ`` at the two cells and
            ``s`` is the place term plus the motion term (both of fixed inputs): a pair of a
            side or depth prompt is then ranked by its place term, and its words' motion
            coefficients are not asked to rank it (with the motion term alone no coefficients
            can, and its loss stays near log 2 for such pairs). None: off.
        shared_coefficients (bool): One set of place, motion and quantity coefficients for all
            classes ("on the left" means the same for cars and pedestrians); the content and
            constant terms stay per class.
        loss_weight (float): Weight of the prior's own heatmap loss in training
            (``σ(bias + init_logit)`` against the referents' heatmaps, with the head's heatmap
            loss; computed by ``TextConditioned3DDetector``); 0 trains it only through the
            summed heatmap.
        base_loss_weight (float): Weight of the head's heatmap loss on its heatmap *before* the
            prior, against the referents (computed by ``TextConditioned3DDetector`` beside the
            head's loss on the sum): the head stays a detector of the prompt's referents on its
            own, as its text fusion alone trains it, and the prior learns what it adds. Without
            it the head may leave the class to the prior too (a below-best prior trained so,
            its bias set to 0, left a class contrast of 0.00). 0: off.
        init_logit (float): The logit its own loss adds to the bias (CenterPoint's heatmap
            init, -2.19: probability 0.1 where the bias is zero).
        suppress (str, optional): Make the prior lower the answer where the prompt's place,
            motion or quantities do not hold and never raise the background much above what
            the head gives it (an additive bias linear in the position raises every empty cell
            on the asked side; trained with it, the demo-size losses spiked to 30-170 with
            gradient norms in the thousands). ``'below-zero'``: return ``bias`` where it is
            negative and ``keep_slope * bias`` where it is positive: every object the prompt
            fits keeps about the head's score, however many there are. ``'below-best'``: return
            ``min(bias - m, 0)``, ``m`` the prompt's largest bias over all classes and cells
            (with ``candidate_score``: over its candidate detections, the class channels and
            cells where the head's heatmap before the prior scores at least that; over all
            where there is none): relative to the best, so further referents are lowered by how
            much less they fit. Neither saturates as a sigmoid gate does: a gate of
            ``log σ(bias + 2)`` learned the class, its "keep" side saturated, and no place at
            all, and so did ``'below-best'`` over the candidates with ``best_margin=2`` (no
            gradient within the margin). ``'gate'``: return ``log σ(bias + gate_init)``, the
            head's probability times a gate in (0, 1) (for small probabilities): every object
            the prompt fits keeps about the head's score whatever the others fit, the
            background is never raised; trained by its own binary cross-entropy at the centre
            cells of the prompt's referents (1) and distractors (0), ``gate_loss_weight``,
            only: the losses of the sum do not reach it (their background term, summed over
            every empty cell, closed the gate on the referents too). All need
            ``loss_weight=0`` (train them with the detector's ``referent_loss``). None: the
            additive bias.
        keep_slope (float): Slope of ``'below-zero'`` above zero (> 0: a fitting distractor
            still gets a gradient).
        candidate_score (float, optional): See ``'below-best'`` (None: every cell).
        best_margin (float): With ``'below-best'``, cells within this many logits of the best
            candidate keep the head's score (``min(bias - m + best_margin, 0)``): a prompt's
            further referents fit about as well as its best one.
        test_best_margin (float, optional): ``best_margin`` in eval mode only (None: the same
            as in training). Trained at 0, every cell has a gradient; at inference a margin
            keeps a prompt's further referents that fit almost as well as its best one at
            about the head's score.
        peak_window (int, optional): Odd ``k``: every cell takes the output at the cell where
            the head's own heatmap (before the prior) is highest within the ``k x k`` window
            around it, per class. The prior then moves scores between objects but not an
            object's peak between cells: a bias that rises across an object (a side or depth
            term) would make a neighbour of its centre cell the peak, and the box is decoded
            there with a regression trained at the centre (on the demo's 0.64 m head cells,
            one cell off fails the pedestrian's and cyclist's IoU). The gradient then reaches
            the output at those peak cells only. None: the output at every cell as it is.
        gate_init (float): With ``'gate'``, the logit added to the bias (3: at the zero bias of
            the start the gate is 0.95, the head's answer about as it is).
        gate_power (float): With ``'gate'``, the output is ``gate_power * log σ``: the head's
            probability times the gate to that power (its own loss still scores ``σ``), a
            sharper answer from the same gate.
        gate_loss_weight (float): With ``'gate'``, the weight of the gate's own loss above
            (computed by ``TextConditioned3DDetector`` at the centre cells of the sample's
            referents and of the distractors ``frame_distractors`` adds); must be > 0 with
            ``'gate'`` (the sum's losses do not reach the gate).
        gate_negative_score (float, optional): With ``gate_loss_weight``, the gate's loss also
            scores 0 at the head's own answers (local maxima of its probability before the
            prior of at least this) outside every referent's target Gaussian: other classes,
            objects no prompt names, the head's false positives, which the frame's other
            prompts' referents (the distractors) rarely include. None: off.
        gate_negatives (int): At most this many such answers per prompt, the strongest.
        gate_answer_weight (float): With ``'gate'``, the weight of a second loss of the gate:
            its binary cross-entropy at every cell and class channel against the referents'
            target heatmaps (a Gaussian each, soft targets), weighted by the head's probability
            there before the prior (detached) and averaged over those weights: the gate learns
            at every answer the head would give (the referents and the frame's other objects of
            the class alike), not at the centre cells alone (computed by
            ``TextConditioned3DDetector``, ``loss_prior_gate_answers``). 0: off.
        rank_loss_weight (float): Weight of a ranking loss of the prior's output in training
            (``loss_prior_rank``, computed by ``TextConditioned3DDetector``): per sample, the
            mean over every (referent, distractor) pair of ``softplus(out_d - out_r)``, the
            output at the two objects' centre cells and class channels; the frame's
            distractors come from ``Talk2RadarDataset(frame_distractors=True)`` (a sample
            without both gives no pair). A relative prior only has to rank a frame's objects,
            and the summed heatmap's losses teach that weakly: at demo size the trained
            3 x 3 / 7 x 7 form put an "approaching" referent above the class's other objects
            of its frame in 72 % of pairs, a logistic regression on its own motion channels
            in 100 % (``benchmarks/motion_ranking.py``). With weight 1 (the mean of three
            demo-size seeds, docs/prompt_following.md) side and depth rose to +0.88 / +0.90,
            motion stayed at +0.48. Not with ``'gate'`` (its output carries no gradient).
            0: off.
        test_scale (float, optional): In eval mode only, the output times this (0: the head's
            answer alone; below 1 a milder prior: on the demo-size 3 x 3 / 7 x 7 relative form,
            0.5 raised the EAA mAP from 18.93 to 23.41 and lowered the side contrast from
            +0.83 to +0.75). None: as trained.
        detach_head (bool): In training, the summed heatmap takes the head's heatmap detached
            (read by ``TextConditioned3DDetector``): the losses of the sum (the head's heatmap
            loss, the referent loss) train the prior only, and the head's heatmap learns from
            ``base_loss_weight`` alone, as its text fusion alone trains it. Trained through the
            sum, the head makes up for the prior's lowering at the referents and fights its own
            loss before the prior: at demo size the head of a trained below-best prior, the
            prior set to 0, had an EAA / DCA mAP of 18.29 / 18.12 against GGF's 23.23 / 23.33.
            Needs ``base_loss_weight > 0`` and a prior the sum trains (not ``'gate'``).
        norm_cfg (dict): Norm after ``ψ``'s conv.
        act_cfg (dict): Activation after it.
        init_cfg (dict, optional): mmengine init config.

    Raises:
        ValueError: A range that is not 6 numbers with x1 > x0 and y1 > y0, or a
            non-positive size or step.
    """

    def __init__(
        self,
        in_channels: int,
        text_channels: int,
        num_classes: int,
        point_cloud_range: Sequence[float],
        token_channels: int = 64,
        content_channels: int = 16,
        x_step: float = 2.5,
        y_step: float = 1.5,
        word_buckets: int = 0,
        quantity_buckets: int = 0,
        max_quantities: int = 4,
        length_softness: float = 1.0,
        speed_softness: float = 0.5,
        motion_map: Optional[dict] = None,
        standardize_motion: bool = False,
        motion_discriminant: Optional[dict] = None,
        motion_encoder: Optional[dict] = None,
        motion_replay: Optional[dict] = None,
        shared_coefficients: bool = False,
        loss_weight: float = 1.0,
        base_loss_weight: float = 0.0,
        init_logit: float = -2.19,
        suppress: Optional[str] = None,
        keep_slope: float = 0.05,
        candidate_score: Optional[float] = None,
        best_margin: float = 0.0,
        test_best_margin: Optional[float] = None,
        peak_window: Optional[int] = None,
        gate_init: float = 3.0,
        gate_power: float = 1.0,
        gate_loss_weight: float = 0.0,
        gate_negative_score: Optional[float] = None,
        gate_negatives: int = 8,
        gate_answer_weight: float = 0.0,
        rank_loss_weight: float = 0.0,
        test_scale: Optional[float] = None,
        detach_head: bool = False,
        norm_cfg: dict = dict(type='BN2d', eps=1e-3, momentum=0.01),
        act_cfg: dict = dict(type='ReLU'),
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(init_cfg)
        self.position = BEVPositionEncoder(point_cloud_range, x_step, y_step, 'PromptHeatmapPrior')
        pcr = self.position.point_cloud_range
        sizes = (in_channels, text_channels, num_classes, token_channels, content_channels)
        if word_buckets < 0 or quantity_buckets < 0:
            raise ValueError(
                f'PromptHeatmapPrior: word_buckets and quantity_buckets must be >= 0, got '
                f'{word_buckets} and {quantity_buckets}'
            )
        if max_quantities < 1 or min(length_softness, speed_softness) <= 0:
            raise ValueError(
                f'PromptHeatmapPrior: max_quantities must be >= 1 and the softnesses positive, '
                f'got {max_quantities}, {length_softness}, {speed_softness}'
            )
        weights = (loss_weight, base_loss_weight, gate_loss_weight, gate_answer_weight)
        if min(*weights, rank_loss_weight) < 0:
            raise ValueError(
                f'PromptHeatmapPrior: loss_weight, base_loss_weight, gate_loss_weight, '
                f'gate_answer_weight and rank_loss_weight must be >= 0, got {weights} and '
                f'{rank_loss_weight}'
            )
        if rank_loss_weight > 0 and suppress == 'gate':
            raise ValueError(
                "PromptHeatmapPrior: rank_loss_weight ranks the prior's output, which "
                "suppress='gate' gives without a gradient (train the gate by gate_loss_weight)"
            )
        if suppress == 'gate' and gate_loss_weight <= 0:
            raise ValueError(
                "PromptHeatmapPrior: suppress='gate' needs gate_loss_weight > 0 (the losses of "
                'the summed heatmap do not reach the gate)'
            )
        if (gate_loss_weight > 0 or gate_answer_weight > 0) and suppress != 'gate':
            raise ValueError(
                f'PromptHeatmapPrior: gate_loss_weight and gate_answer_weight are losses of '
                f"suppress='gate', got suppress={suppress!r}"
            )
        if detach_head and (base_loss_weight <= 0 or suppress == 'gate'):
            raise ValueError(
                'PromptHeatmapPrior: detach_head needs base_loss_weight > 0 (the head would not '
                "learn its heatmap) and a prior the sum trains (not suppress='gate'), got "
                f'base_loss_weight={base_loss_weight}, suppress={suppress!r}'
            )
        if candidate_score is not None and not 0 < candidate_score < 1:
            raise ValueError(
                f'PromptHeatmapPrior: candidate_score must be in (0, 1), got {candidate_score}'
            )
        if suppress not in SUPPRESS_MODES:
            raise ValueError(
                f'PromptHeatmapPrior: suppress must be one of {SUPPRESS_MODES}, got {suppress!r}'
            )
        if not 0 < keep_slope <= 1:
            raise ValueError(f'PromptHeatmapPrior: keep_slope must be in (0, 1], got {keep_slope}')
        if suppress is not None and loss_weight > 0:
            raise ValueError(
                f'PromptHeatmapPrior: suppress={suppress!r} has no loss of its own (its output '
                'cannot reach a referent heatmap of 1): set loss_weight=0 and train it with the '
                "detector's referent_loss"
            )
        if min(sizes) <= 0 or min(x_step, y_step) <= 0:
            raise ValueError(
                'PromptHeatmapPrior: in_channels, text_channels, num_classes, token_channels, '
                f'content_channels, x_step and y_step must be positive, got {sizes} and '
                f'steps {(x_step, y_step)}'
            )
        self.in_channels = in_channels
        self.text_channels = text_channels
        self.num_classes = num_classes
        # classes the place / motion / quantity coefficients are read for (1: shared)
        self.num_coef = 1 if shared_coefficients else num_classes
        num_coef = self.num_coef
        self.point_cloud_range = pcr
        self.content_channels = content_channels
        self.x_step = x_step
        self.y_step = y_step
        self.loss_weight = float(loss_weight)
        self.base_loss_weight = float(base_loss_weight)
        self.gate_init = float(gate_init)
        if gate_power <= 0:
            raise ValueError(f'PromptHeatmapPrior: gate_power must be > 0, got {gate_power}')
        self.gate_power = float(gate_power)
        self.gate_loss_weight = float(gate_loss_weight)
        if gate_negative_score is not None and not 0 < gate_negative_score < 1:
            raise ValueError(
                f'PromptHeatmapPrior: gate_negative_score must be in (0, 1), got '
                f'{gate_negative_score}'
            )
        if gate_negatives < 1:
            raise ValueError(
                f'PromptHeatmapPrior: gate_negatives must be >= 1, got {gate_negatives}'
            )
        self.gate_negative_score = gate_negative_score
        self.gate_negatives = int(gate_negatives)
        self.gate_answer_weight = float(gate_answer_weight)
        self.rank_loss_weight = float(rank_loss_weight)
        self.detach_head = bool(detach_head)
        if test_scale is not None and test_scale < 0:
            raise ValueError(f'PromptHeatmapPrior: test_scale must be >= 0, got {test_scale}')
        self.test_scale = None if test_scale is None else float(test_scale)
        self.last_gate_logits: Optional[Tensor] = None  # set by forward in training ('gate')
        self.init_logit = float(init_logit)
        self.suppress = suppress
        self.keep_slope = float(keep_slope)
        if best_margin < 0:
            raise ValueError(f'PromptHeatmapPrior: best_margin must be >= 0, got {best_margin}')
        self.best_margin = float(best_margin)
        if test_best_margin is not None and test_best_margin < 0:
            raise ValueError(
                f'PromptHeatmapPrior: test_best_margin must be >= 0, got {test_best_margin}'
            )
        self.test_best_margin = None if test_best_margin is None else float(test_best_margin)
        if peak_window is not None and (
            int(peak_window) != peak_window or peak_window < 1 or peak_window % 2 == 0
        ):
            raise ValueError(
                f'PromptHeatmapPrior: peak_window must be an odd positive integer, got '
                f'{peak_window!r}'
            )
        self.peak_window = None if peak_window is None else int(peak_window)
        self.candidate_logit = (
            None if candidate_score is None else math.log(candidate_score / (1 - candidate_score))
        )
        self.num_position = self.position.num_channels
        self.token_mlp = nn.Sequential(
            nn.Linear(text_channels, token_channels),
            nn.ReLU(inplace=True),
            nn.Linear(token_channels, token_channels),
        )
        # the max over tokens differs little between prompts that differ in one word: the
        # norm puts those differences on the scale the coefficient maps read
        self.prompt_norm = nn.LayerNorm(token_channels)
        self.word_buckets = word_buckets
        self.words = (
            nn.EmbeddingBag(word_buckets, token_channels, mode='sum') if word_buckets else None
        )
        self.motion_map = None
        if motion_map is not None:
            self.motion_map = dict(motion_map)
            self.motion_points_key = self.motion_map.pop('points_key', 'points')
            # fail at build time on a bad option, not at the first batch
            radar_motion_map([None], pcr, 1, 1, **self.motion_map)
            self.motion_extremes = bool(self.motion_map.get('extremes', False))
            self.num_motion = motion_channels(
                self.motion_extremes, bool(self.motion_map.get('doppler_profile', False))
            )
        if standardize_motion and self.motion_map is None:
            raise ValueError('PromptHeatmapPrior: standardize_motion needs motion_map')
        self.motion_encoder = None
        if motion_encoder is not None:
            if self.motion_map is None:
                raise ValueError('PromptHeatmapPrior: motion_encoder needs motion_map')
            options = dict(motion_encoder)
            hidden = int(options.pop('hidden', 32))
            features = int(options.pop('features', 16))
            if options or hidden < 1 or features < 1:
                raise ValueError(
                    f'PromptHeatmapPrior: motion_encoder takes positive hidden and features, '
                    f'got {dict(motion_encoder)}'
                )
            self.encoder_norm = nn.BatchNorm1d(self.num_motion, affine=False)
            self.motion_encoder = nn.Sequential(
                nn.Conv2d(self.num_motion, hidden, 1),
                nn.ReLU(inplace=True),
                nn.Conv2d(hidden, features, 1),
            )
        if self.motion_map is not None:
            # what the motion term reads: the channels, then the encoder's features
            self.num_motion_read = self.num_motion + (features if motion_encoder else 0)
            self.w_motion = nn.Linear(token_channels, num_coef * self.num_motion_read)
        # statistics of the fixed motion channels only: no affine part (the coefficients are
        # the prompt's), no gradient flows into the map
        self.motion_norm = (
            nn.BatchNorm1d(self.num_motion, affine=False) if standardize_motion else None
        )
        self.motion_discriminant = None
        # (motion map, word ids, prompt vectors) of a training forward, for the detector
        self.last_motion_observation = None
        if motion_discriminant is not None:
            if self.motion_map is None or not word_buckets:
                raise ValueError(
                    'PromptHeatmapPrior: motion_discriminant needs motion_map and word_buckets'
                )
            options = dict(motion_discriminant)
            # the score is 0 until the first observation: a non-zero start keeps the prior
            # at its text fusion alone at the first step and reads the score from the second
            self.discriminant_scale_init = float(options.pop('scale_init', 1.0))
            self.motion_discriminant = WordMotionDiscriminant(
                word_buckets, self.num_motion, **options
            )
            self.w_discriminant = nn.Linear(token_channels, num_coef)
        self.motion_replay = None
        self.replay_place = False
        if motion_replay is not None:
            if self.motion_map is None:
                raise ValueError('PromptHeatmapPrior: motion_replay needs motion_map')
            options = dict(motion_replay)
            self.replay_batch = int(options.pop('batch', 64))
            self.replay_loss_weight = float(options.pop('loss_weight', 1.0))
            self.replay_place = bool(options.pop('place', False))
            if self.replay_batch < 1 or self.replay_loss_weight < 0:
                raise ValueError(
                    f'PromptHeatmapPrior: motion_replay needs batch >= 1 and loss_weight >= 0, '
                    f'got {dict(motion_replay)}'
                )
            try:
                # with place: each stored cell is its motion channels, then its φ
                self.motion_replay = MotionReplay(
                    self.num_motion + (self.num_position if self.replay_place else 0),
                    token_channels,
                    **options,
                )
            except TypeError as err:
                raise ValueError(f'PromptHeatmapPrior: motion_replay: {err}') from err
        self.quantity_buckets = quantity_buckets
        self.max_quantities = max_quantities
        self.length_softness = float(length_softness)
        self.speed_softness = float(speed_softness)
        # per quantity: steps of forward distance and range; with the motion map also of the
        # mean Doppler magnitude and the trail speed (and with its extremes of the largest
        # cell's mean magnitude)
        self.num_quantity_features = 2
        if self.motion_map is not None:
            self.num_quantity_features += 2 + self.motion_extremes
        if quantity_buckets:
            self.quantity_context = nn.EmbeddingBag(quantity_buckets, token_channels, mode='sum')
            self.w_quantity = nn.Linear(token_channels, num_coef * self.num_quantity_features)
        if word_buckets:
            # each word's own coefficients of the place (and motion) maps: a word's rows get a
            # gradient only from the prompts that hold it, so "left" learns from every "left"
            # prompt undisturbed by the others (the dense maps below are shared by all words)
            num_motion = self.num_motion_read if self.motion_map is not None else 0
            num_direct = self.num_position + num_motion
            self.word_coefficients = nn.EmbeddingBag(
                word_buckets, num_coef * num_direct, mode='sum'
            )
        if quantity_buckets:
            self.quantity_coefficients = nn.EmbeddingBag(
                quantity_buckets, num_coef * self.num_quantity_features, mode='sum'
            )
        self.w_place = nn.Linear(token_channels, num_coef * self.num_position)
        self.w_content = nn.Linear(token_channels, num_classes * content_channels)
        self.w_bias = nn.Linear(token_channels, num_classes)
        self.content = ConvModule(
            in_channels,
            content_channels,
            1,
            conv_cfg=dict(type='Conv2d'),
            norm_cfg=norm_cfg,
            act_cfg=act_cfg,
        )

    def init_weights(self) -> None:
        """The init of mmengine, then the coefficient maps at zero: no bias at the start."""
        super().init_weights()
        for name in COEFFICIENT_LAYERS:  # those this module has (by its options)
            layer = getattr(self, name, None)
            if layer is not None:
                nn.init.zeros_(layer.weight)
                if getattr(layer, 'bias', None) is not None:
                    nn.init.zeros_(layer.bias)
        if self.motion_discriminant is not None:
            nn.init.constant_(self.w_discriminant.bias, self.discriminant_scale_init)
        if self.quantity_buckets:
            nn.init.normal_(self.quantity_context.weight, std=0.3)
        if self.words is not None:
            # distinct random rows: words tell prompts apart from the first step
            nn.init.normal_(self.words.weight, std=0.3)

    def _standardized(self, motion: Tensor, norm: nn.BatchNorm1d, running: bool = False) -> Tensor:
        """``motion`` ``(B, M, H, W)`` standardised per channel over the cells with points.

        By ``norm``'s statistics (its running ones with ``running``). Cells whose every
        channel is 0 (no radar point in the means' window nor the extremes') stay 0. In
        training with fewer than two such cells the running statistics are used (a batch norm
        of one value has no variance).
        """
        occupied = (motion != 0).any(1)  # (B, H, W)
        cells = motion.permute(0, 2, 3, 1)[occupied]  # (K, M)
        if self.training and not running and cells.shape[0] >= 2:
            cells = norm(cells)
        else:
            cells = F.batch_norm(
                cells, norm.running_mean, norm.running_var, training=False, eps=norm.eps
            )
        out = motion.new_zeros(motion.shape[0], *motion.shape[2:], motion.shape[1])
        out[occupied] = cells
        return out.permute(0, 3, 1, 2)

    def _place_coefficients(self, p: Tensor, direct: Optional[Tensor]) -> Tensor:
        """The place term's coefficients ``(B, num_coef, K)``.

        From the prompt vectors ``p`` ``(B, T)`` plus, with ``word_buckets``, the place part of
        the words' own rows ``direct`` ``(B, num_coef, K + num_motion_read)`` (not divided by
        the square root of ``K``, as the term itself is).
        """
        place = self.w_place(p).view(len(p), self.num_coef, self.num_position)
        if direct is not None:
            place = place + direct[:, :, : self.num_position] * math.sqrt(self.num_position)
        return place

    def _motion_coefficients(self, p: Tensor, direct: Optional[Tensor]) -> Tensor:
        """The motion term's coefficients ``(B, num_coef, num_motion_read)``.

        From the prompt vectors ``p`` ``(B, T)`` plus, with ``word_buckets``, the motion part
        of the words' own rows ``direct`` ``(B, num_coef, P + num_motion_read)`` (not divided
        by the square root of the number of features, as the place rows).
        """
        coef = self.w_motion(p).view(len(p), self.num_coef, self.num_motion_read)
        if direct is not None:
            coef = coef + direct[:, :, self.num_position :] * math.sqrt(self.num_motion_read)
        return coef

    def _motion_read(self, motion: Tensor, running: bool = False) -> Tensor:
        """What the motion term reads ``(B, num_motion_read, H, W)`` of a motion map.

        Of ``motion`` ``(B, M, H, W)``: the channels (standardised with
        ``standardize_motion``), then the encoder's features (0 where no radar point);
        ``running``: with the running statistics.
        """
        read = motion
        if self.motion_norm is not None:
            read = self._standardized(motion, self.motion_norm, running)
        if self.motion_encoder is not None:
            occupied = (motion != 0).any(1, keepdim=True)
            encoded = self.motion_encoder(self._standardized(motion, self.encoder_norm, running))
            read = torch.cat([read, encoded * occupied], 1)
        return read

    def motion_replay_loss(self) -> Optional[Tensor]:
        """The replay's loss: the motion term (and the place term) ranked on stored pairs.

        ``loss_weight`` times the mean of ``softplus(s_d - s_r)`` over ``batch`` pairs; None
        before the first pair (``motion_replay``). The motion term of a stored pair is the one
        :meth:`forward` adds at the object's cell and class channel: coefficients from the
        stored prompt vector and the prompt's words' own rows, over the channels and the
        encoder's features (read with the running statistics: the replay is no batch of the
        current maps); with ``place`` the place term likewise, over the stored cell's position
        encoding.
        """
        if self.motion_replay is None:
            raise RuntimeError('PromptHeatmapPrior: motion_replay_loss without motion_replay')
        pairs = self.motion_replay.sample(self.replay_batch)
        if not pairs:
            return None
        dev, dtype = self.w_motion.weight.device, self.w_motion.weight.dtype
        pairs = {k: v.to(dev) for k, v in pairs.items()}
        n = len(pairs['prompt'])
        direct = None
        if self.words is not None:  # the words' own rows, a bag per pair (padding weighs 0)
            direct = self.word_coefficients(
                pairs['words'], per_sample_weights=pairs['word_mask'].to(dtype)
            ).view(n, self.num_coef, -1)
        prompt = pairs['prompt'].to(dtype)
        coef = self._motion_coefficients(prompt, direct)
        place = self._place_coefficients(prompt, direct) if self.replay_place else None
        rows, m = torch.arange(n, device=dev), self.num_motion
        scores = []
        for key in ('referent', 'distractor'):
            cell = pairs[key].to(dtype)  # (n, M [+ K])
            read = self._motion_read(cell[:, :m, None, None], running=True)[:, :, 0, 0]
            # the class channel's coefficients (one set when they are shared)
            label = pairs[f'{key}_label'] if self.num_coef > 1 else 0
            score = (coef[rows, label] * read).sum(1) / math.sqrt(self.num_motion_read)
            if place is not None:
                score = score + (place[rows, label] * cell[:, m:]).sum(1) / math.sqrt(
                    self.num_position
                )
            scores.append(score)
        return self.replay_loss_weight * F.softplus(scores[1] - scores[0]).mean()

    @property
    def observes_motion(self) -> bool:
        """Whether the detector hands this module the training objects' motion cells.

        For ``motion_discriminant`` or ``motion_replay``.
        """
        return self.motion_discriminant is not None or self.motion_replay is not None

    @property
    def reads_heatmap(self) -> bool:
        """Whether :meth:`forward` needs the head's heatmap (candidates or peak windows)."""
        return self.candidate_logit is not None or self.peak_window is not None

    def position_encoding(self, height: int, width: int, device: torch.device) -> Tensor:
        """:func:`bev_position_encoding` ``(K, H, W)`` of this module's range, cached."""
        return self.position(height, width, device)

    def prompt_vector(
        self,
        text: TextFeatures,
        prompts: Optional[Sequence[str]] = None,
        bags: Optional[Tuple[Tensor, Tensor]] = None,
    ) -> Tensor:
        """The prompt vector ``(B, T)``.

        The normalised max over the valid tokens of the token MLP, plus the sum of the word
        table's rows of the prompt's words (with ``word_buckets``; ``bags``: their ids and
        offsets as :meth:`_word_bags` gives them, if already computed).

        Raises:
            ValueError: The module has a word table and ``prompts`` is not one per row.
        """
        tokens = self.token_mlp(text.tokens)
        tokens = tokens.masked_fill(~text.mask[:, :, None], float('-inf'))
        p = self.prompt_norm(tokens.amax(dim=1))
        if self.words is None:
            return p
        if prompts is None or len(prompts) != p.shape[0]:
            raise ValueError(
                f'PromptHeatmapPrior: word_buckets={self.word_buckets} needs the prompts '
                f'themselves, one per map (got {None if prompts is None else len(prompts)} '
                f'for {p.shape[0]})'
            )
        if bags is None:
            bags = self._word_bags(self._word_ids(prompts), p.device)
        return p + self.words(*bags)

    def _word_ids(self, prompts: Sequence[str]) -> List[List[int]]:
        """Per prompt its hashed word bucket ids (:func:`hashed_word_ids`)."""
        return [hashed_word_ids(str(q), self.word_buckets) for q in prompts]

    @staticmethod
    def _word_bags(ids: List[List[int]], device: torch.device) -> Tuple[Tensor, Tensor]:
        """The prompts' word ids, flat, and the offset of each prompt's (for EmbeddingBag)."""
        flat = torch.tensor([i for row in ids for i in row], dtype=torch.long, device=device)
        offsets = torch.tensor(
            [0] + [len(row) for row in ids[:-1]], dtype=torch.long, device=device
        ).cumsum(0)
        return flat, offsets

    def forward(
        self,
        x: Tensor,
        text: TextFeatures,
        prompts: Optional[Sequence[str]] = None,
        points: Optional[Sequence[Optional[Tensor]]] = None,
        heatmap: Optional[Tensor] = None,
    ) -> Tensor:
        """The bias to add to the heatmap logits.

        Args:
            x (Tensor): The head's input ``(B, C, H, W)`` (rows along y, columns along x, as
                mmdet3d's BEV maps).
            text (TextFeatures): One prompt per map: tokens ``(B, L, C_t)``, mask ``(B, L)``
                (at least one valid token per prompt).
            prompts (Sequence[str], optional): The prompts' text (needed with
                ``word_buckets`` or ``quantity_buckets``).
            points (Sequence[Tensor], optional): One radar cloud ``(N_i, F)`` per map (needed
                with ``motion_map``).
            heatmap (Tensor, optional): The head's heatmap logits ``(B, N, H, W)`` before the
                prior (the candidates of ``suppress='below-best'``, the peaks of
                ``peak_window``).

        Returns:
            Tensor: ``(B, N, H, W)`` logit bias (minus its maximum over ``N, H, W`` per prompt
            with ``suppress``).

        Raises:
            ValueError: Shapes that do not match the module or each other, or missing
                prompts or points.
        """
        if x.dim() != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f'PromptHeatmapPrior: expected a (B, {self.in_channels}, H, W) map, '
                f'got {tuple(x.shape)}'
            )
        if text.tokens.shape[0] != x.shape[0] or text.channels != self.text_channels:
            raise ValueError(
                f'PromptHeatmapPrior: {text.tokens.shape[0]} prompts of width {text.channels} '
                f'for {x.shape[0]} maps (expected width {self.text_channels})'
            )
        b, _, h, w = x.shape
        # the prompts' hashed words, once for the word table, the words' own coefficients and
        # the motion discriminant
        ids = bags = None
        if self.word_buckets and prompts is not None and len(prompts) == b:
            ids = self._word_ids(prompts)
            if self.words is not None:
                bags = self._word_bags(ids, x.device)
        p = self.prompt_vector(text, prompts, bags)  # (B, T)
        pos = self.position_encoding(h, w, x.device).to(x.dtype)  # (K, H, W)
        # The place and content terms over the square root of the number of maps they sum
        # (K, P): a sum of K maps that each move by the learning rate per Adam step would move
        # the bias by several logits a step.
        direct = None
        if self.words is not None:  # each word's own coefficients, not divided by sqrt(K)
            direct = self.word_coefficients(*bags).view(b, self.num_coef, -1)
        place = self._place_coefficients(p, direct)
        bias = torch.einsum('bnk,khw->bnhw', place, pos) / math.sqrt(self.num_position)
        content = self.w_content(p).view(b, self.num_classes, self.content_channels)
        feats = self.content(x)
        bias = bias + torch.einsum('bnp,bphw->bnhw', content, feats) / math.sqrt(
            self.content_channels
        )
        motion = None
        if self.motion_map is not None:
            if points is None or len(points) != b:
                raise ValueError(
                    f'PromptHeatmapPrior: motion_map needs one radar cloud per map (inputs '
                    f'{self.motion_points_key!r}), got '
                    f'{None if points is None else len(points)} for {b}'
                )
            motion = radar_motion_map(points, self.point_cloud_range, h, w, **self.motion_map)
            motion = motion.to(device=x.device, dtype=x.dtype)  # (B, M, H, W)
            m_read = self.num_motion_read
            coef = self._motion_coefficients(p, direct)
            read = self._motion_read(motion)
            bias = bias + torch.einsum('bnm,bmhw->bnhw', coef, read) / math.sqrt(m_read)
            if self.motion_discriminant is not None:
                if ids is None:
                    raise ValueError('PromptHeatmapPrior: motion_discriminant needs the prompts')
                score = self.motion_discriminant.score(motion, ids)  # (B, H, W), no gradient
                scale = self.w_discriminant(p)  # (B, N)
                bias = bias + scale[:, :, None, None] * score[:, None]
            if self.training and self.observes_motion:
                # the detector adds the referents' and distractors' cells to the statistics
                # and to the replay
                words = ids if ids is not None else [[] for _ in range(b)]
                self.last_motion_observation = (motion.detach(), words, p.detach())
        if self.quantity_buckets:
            bias = bias + self._quantity_bias(p, prompts, motion, h, w)
        bias = bias + self.w_bias(p)[:, :, None, None]
        if self.suppress == 'below-zero':
            bias = torch.minimum(bias, self.keep_slope * bias)
        elif self.suppress == 'below-best':  # <= 0 also where a non-candidate cell has more
            best = self._best_candidate(bias, heatmap)[:, None, None, None]
            margin = self.best_margin
            if not self.training and self.test_best_margin is not None:
                margin = self.test_best_margin
            bias = (bias - best + margin).clamp(max=0)
        elif self.suppress == 'gate':  # log σ: the head's probability times the gate's
            logits = bias + self.gate_init
            # trained by its own loss only (TextConditioned3DDetector, from the logits: exact
            # where log σ saturates): through the sum the heatmap loss's background term,
            # summed over every empty cell, closed the gate on the referents too
            self.last_gate_logits = logits if self.training else None
            bias = self.gate_power * F.logsigmoid(logits.detach() if self.training else logits)
        if self.peak_window is not None:
            bias = self._at_peaks(bias, heatmap)
        if not self.training and self.test_scale is not None:
            bias = bias * self.test_scale
        return bias

    def _at_peaks(self, bias: Tensor, heatmap: Optional[Tensor]) -> Tensor:
        """``(B, N, H, W)``: each cell's ``bias`` taken at the head's peak around it."""
        if heatmap is None or heatmap.shape != bias.shape:
            raise ValueError(
                f"PromptHeatmapPrior: peak_window needs the head's heatmap of the bias's "
                f'shape {tuple(bias.shape)}, got '
                f'{None if heatmap is None else tuple(heatmap.shape)}'
            )
        k = self.peak_window
        _, peak = F.max_pool2d(
            heatmap.detach(), k, stride=1, padding=k // 2, return_indices=True
        )  # (B, N, H, W): flat index into H * W of the strongest cell of each window
        return bias.flatten(2).gather(2, peak.flatten(2)).view_as(bias)

    def _best_candidate(self, bias: Tensor, heatmap: Optional[Tensor]) -> Tensor:
        """``(B,)``: the largest bias among the head's candidates (``'below-best'``)."""
        flat = bias.flatten(1)
        best = flat.amax(1)
        if heatmap is None or self.candidate_logit is None:
            return best
        if heatmap.shape != bias.shape:
            raise ValueError(
                f'PromptHeatmapPrior: heatmap {tuple(heatmap.shape)} for a bias of '
                f'{tuple(bias.shape)}'
            )
        candidate = heatmap.detach().flatten(1) >= self.candidate_logit
        masked = flat.masked_fill(~candidate, float('-inf')).amax(1)
        return torch.where(candidate.any(1), masked, best)

    def _metric_grid(self, height: int, width: int, device: torch.device) -> Tensor:
        """``(2, H, W)`` forward distance x and range of every cell centre (m)."""
        x0, y0, _, x1, y1, _ = self.point_cloud_range
        xs = x0 + (torch.arange(width, device=device) + 0.5) * (x1 - x0) / width
        ys = y0 + (torch.arange(height, device=device) + 0.5) * (y1 - y0) / height
        gy, gx = torch.meshgrid(ys.float(), xs.float(), indexing='ij')
        return torch.stack([gx, torch.hypot(gx, gy)])

    def _quantity_bias(
        self,
        p: Tensor,
        prompts: Optional[Sequence[str]],
        motion: Optional[Tensor],
        height: int,
        width: int,
    ) -> Tensor:
        """``(B, N, H, W)``: the sum over every prompt's quantities of their soft-step terms."""
        b = p.shape[0]
        if prompts is None or len(prompts) != b:
            raise ValueError(
                f'PromptHeatmapPrior: quantity_buckets={self.quantity_buckets} needs the '
                f'prompts themselves, one per map (got '
                f'{None if prompts is None else len(prompts)} for {b})'
            )
        rows, values, ids, offsets = [], [], [], []
        for i, prompt in enumerate(prompts):
            for q in prompt_quantities(str(prompt), self.max_quantities):
                rows.append(i)
                values.append(q.value)
                offsets.append(len(ids))
                ids.extend(zlib.crc32(c.encode()) % self.quantity_buckets for c in q.context)
        out = p.new_zeros(b, self.num_coef, height, width)
        if not rows:
            return out
        dev = p.device
        rows_t = torch.tensor(rows, dtype=torch.long, device=dev)
        value = torch.tensor(values, dtype=p.dtype, device=dev)[:, None, None]  # (Q, 1, 1)
        ids_t = torch.tensor(ids, dtype=torch.long, device=dev)
        offsets_t = torch.tensor(offsets, dtype=torch.long, device=dev)
        ctx = self.quantity_context(ids_t, offsets_t)
        ctx = ctx + p.index_select(0, rows_t)  # (Q, T): the words around it and the prompt
        coef = self.w_quantity(ctx).view(len(rows), self.num_coef, self.num_quantity_features)
        # the contexts' own coefficients, not divided by sqrt(F) (as the words' above)
        direct = self.quantity_coefficients(ids_t, offsets_t).view_as(coef)
        coef = coef + direct * math.sqrt(self.num_quantity_features)
        grid = self._metric_grid(height, width, dev).to(p.dtype)  # (2, H, W)
        steps = [
            torch.sigmoid((grid[0] - value) / self.length_softness),
            torch.sigmoid((grid[1] - value) / self.length_softness),
        ]
        if motion is not None:
            scale = float(self.motion_map.get('velocity_scale', 5.0))
            m = motion.index_select(0, rows_t) * scale  # m/s
            # mean Doppler magnitude and trail speed (channels of radar_motion_map)
            steps.append(torch.sigmoid((m[:, 3] - value) / self.speed_softness))
            steps.append(torch.sigmoid((m[:, 6] - value) / self.speed_softness))
            if self.motion_extremes:  # the window's largest cell mean magnitude
                steps.append(
                    torch.sigmoid((m[:, NUM_MOTION_CHANNELS + 2] - value) / self.speed_softness)
                )
        feats = torch.stack(
            [s.expand(len(rows), height, width) for s in steps], dim=1
        )  # (Q, F, H, W)
        per_q = torch.einsum('qnf,qfhw->qnhw', coef, feats) / math.sqrt(self.num_quantity_features)
        return out.index_add(0, rows_t, per_q)
