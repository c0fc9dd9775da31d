"""Place-Gated Fusion (PGF): GGF whose gate varies over the BEV map with the prompt.

GGF (eq. 6) gates the channels of ``F_G`` with one vector per prompt, on features that are
translation-equivariant, and the CenterPoint head is translation-equivariant too: nothing in the
model can make "on the left" or "25 to 40 m away" act on one part of the map and not on another.
PGF keeps GGF's graph features ``F_G`` (eqs. 3-4) and computes, per prompt, ``R`` prior maps
over the BEV grid:

* a *place* prior, a prompt-predicted linear combination of fixed encodings of every cell's
  metric position (:func:`bev_position_encoding`: x, y, range, azimuth, and soft steps along x
  and y, whose differences make bands such as "5 to 15 m" or "beyond 1.5 m to the left");
* a *content* prior, a prompt-predicted 1x1 filter over a projection of the cell's features
  (what the backbone encodes of the radar's compensated radial velocity and the scans' trails:
  "approaching", "crossing", "faster than 5 m/s");

and multiplies GGF's output (eq. 6) by a per-cell, per-channel gate ``2 σ(U · priors)`` (``U`` a
1x1 conv), so a cell can be silenced (factor 0) or amplified (factor 2) per prompt::

    M     = A(p) · φ(x, y) + D(p) · (V F_G) + b(p)           (B, R, H, W)
    F_R|T = (F_G ⊙ σ(t W_T) + F_G) ⊙ 2 σ(U M)

The coefficients ``A, D, b`` are read from ``p``, an attention pooling of the prompt's tokens
(``num_heads`` learned queries over the valid tokens): a frozen sentence encoder's pooled
vector hardly separates "left" from "right" (a mean-difference probe on MiniLM's max- or
mean-pooled vectors tells them apart in about 3 of 4 held-out grammar prompts), while the
tokens "left" and "right" themselves differ. GGF's channel gate keeps its max-pooled vector
``t``. With the priors at zero (as initialised) PGF is GGF.
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
from mmcv.cnn import ConvModule
from mmdet3d.registry import MODELS
from torch import Tensor, nn

from ..layers.bev_position import BEVPositionEncoder
from ..text_encoders import TextFeatures
from .ggf import GatedGraphFusion

__all__ = ['PlaceGatedFusion']


@MODELS.register_module()
class PlaceGatedFusion(GatedGraphFusion):
    """PGF: GGF's graph features gated per cell by prompt-predicted place and content priors.

    Args:
        in_channels (int): BEV channels C.
        text_channels (int): Text feature width C_t.
        point_cloud_range (Sequence[float]): The range the BEV map covers,
            ``[x0, y0, z0, x1, y1, z1]`` (m); every stage covers all of it.
        num_priors (int): Prior maps ``R`` per prompt.
        num_heads (int): Learned token queries of the attention pooling the priors read.
        token_channels (int): Width the tokens are projected to before that pooling.
        content_channels (int): Width ``P`` of the feature projection the content prior reads.
        x_step (float): Spacing of the position encoding's soft steps along x (m).
        y_step (float): The same along y (m).
        k (int): GGF's Max-Relative shift step (cells).
        graph (str): GGF's ``'max_relative'`` or ``'conv'``.
        text_pool (str): Sentence vector: ``'max'``, ``'avg'`` or ``'pooled'``.
        norm_cfg (dict): Norm after each GGF projection.
        act_cfg (dict): Activation after each GGF projection.
        init_cfg (dict, optional): mmengine init config.

    Raises:
        ValueError: A range that is not 6 numbers with x1 > x0 and y1 > y0, a non-positive
            ``num_priors`` / ``content_channels`` / step, or GGF's own errors.
    """

    def __init__(
        self,
        in_channels: int,
        text_channels: int,
        point_cloud_range: Sequence[float],
        num_priors: int = 8,
        num_heads: int = 4,
        token_channels: int = 64,
        content_channels: int = 16,
        x_step: float = 2.5,
        y_step: float = 1.5,
        k: int = 2,
        graph: str = 'max_relative',
        text_pool: str = 'max',
        norm_cfg: dict = dict(type='BN2d', eps=1e-3, momentum=0.01),
        act_cfg: dict = dict(type='ReLU'),
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(
            in_channels, text_channels, k, graph, text_pool, norm_cfg, act_cfg, init_cfg
        )
        self.position = BEVPositionEncoder(point_cloud_range, x_step, y_step, 'PlaceGatedFusion')
        pcr = self.position.point_cloud_range
        sizes = (num_priors, num_heads, token_channels, content_channels, x_step, y_step)
        if min(sizes) <= 0:
            raise ValueError(
                'PlaceGatedFusion: num_priors, num_heads, token_channels, content_channels, '
                f'x_step and y_step must be positive, got {sizes}'
            )
        self.point_cloud_range = pcr
        self.num_priors = num_priors
        self.content_channels = content_channels
        self.x_step = x_step
        self.y_step = y_step
        self.num_position = self.position.num_channels
        self.num_heads = num_heads
        # tokens -> attention-pooled prompt vector p (num_heads x token_channels)
        self.w_token = nn.Linear(text_channels, token_channels)
        self.w_attend = nn.Linear(token_channels, num_heads)
        prompt = num_heads * token_channels
        # p -> coefficients of the place prior, of the content filter, and a prior bias
        self.w_place = nn.Linear(prompt, num_priors * self.num_position)
        self.w_content = nn.Linear(prompt, num_priors * content_channels)
        self.w_prior_bias = nn.Linear(prompt, num_priors)
        self.content = ConvModule(
            in_channels,
            content_channels,
            1,
            conv_cfg=dict(type='Conv2d'),
            norm_cfg=norm_cfg,
            act_cfg=act_cfg,
        )
        self.w_prior = nn.Conv2d(num_priors, in_channels, 1)

    def init_weights(self) -> None:
        """The init of mmengine, then the prior paths near zero: it starts as a channel gate."""
        super().init_weights()
        for layer in (self.w_place, self.w_content, self.w_prior_bias):
            nn.init.normal_(layer.weight, std=1e-2)
            nn.init.zeros_(layer.bias)
        nn.init.zeros_(self.w_prior.weight)  # U = 0: PGF starts as GGF
        nn.init.zeros_(self.w_prior.bias)

    def position_encoding(self, height: int, width: int, device: torch.device) -> Tensor:
        """:func:`bev_position_encoding` ``(K, H, W)`` of this module's range, cached."""
        return self.position(height, width, device)

    def prompt_vector(self, text: TextFeatures) -> Tensor:
        """Attention pooling of the valid tokens with ``num_heads`` learned queries.

        Args:
            text (TextFeatures): Tokens ``(B, L, C_t)`` and mask ``(B, L)``.

        Returns:
            Tensor: ``(B, num_heads * token_channels)``.
        """
        tokens = self.w_token(text.tokens)  # (B, L, T)
        scores = self.w_attend(torch.tanh(tokens))  # (B, L, heads)
        scores = scores.masked_fill(~text.mask[:, :, None], float('-inf'))
        weights = scores.softmax(dim=1)
        return torch.einsum('blh,blt->bht', weights, tokens).flatten(1)

    def priors(self, g: Tensor, sentence: Tensor) -> Tensor:
        """The prompt's prior maps over the grid.

        Args:
            g (Tensor): Graph features ``F_G`` ``(B, C, H, W)``.
            sentence (Tensor): Prompt vectors ``(B, num_heads * token_channels)``
                (:meth:`prompt_vector`).

        Returns:
            Tensor: ``(B, R, H, W)``.
        """
        b, _, h, w = g.shape
        pos = self.position_encoding(h, w, g.device).to(g.dtype)  # (K, H, W)
        place = self.w_place(sentence).view(b, self.num_priors, self.num_position)
        prior = torch.einsum('brk,khw->brhw', place, pos)
        content = self.w_content(sentence).view(b, self.num_priors, self.content_channels)
        prior = prior + torch.einsum('brp,bphw->brhw', content, self.content(g))
        return prior + self.w_prior_bias(sentence)[:, :, None, None]

    def fuse(self, x: Tensor, text: TextFeatures) -> Tensor:
        """``(F_G ⊙ σ(t W_T) + F_G) ⊙ 2 σ(U M)``: x ``(B, C, H, W)`` -> ``(B, C, H, W)``."""
        g = self.graph_features(x)
        gate = self.w_text(self.sentence_vector(text)).sigmoid()[:, :, None, None]
        place = 2 * self.w_prior(self.priors(g, self.prompt_vector(text))).sigmoid()
        return (g * gate + g) * place
