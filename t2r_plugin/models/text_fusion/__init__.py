"""Text/point-cloud fusion: Gated Graph Fusion and the paper's baselines.

* ``base.py``: what every fusion module shares (:class:`BaseFusion`: the ``forward(x, text)``
  interface and its input checks; :func:`pool_text`);
* ``graph.py``: :func:`max_relative_aggregate`, GGF's O(HW) Max-Relative aggregation;
* ``ggf.py``: :class:`GatedGraphFusion` and :class:`MultiStageFusion` (one fusion per stage);
* ``hadamard.py``: :class:`HadamardFusion` (HDP); ``cross_attention.py``:
  :class:`CrossAttentionFusion` (MHCA);
* ``place.py``: :class:`PlaceGatedFusion` (PGF): GGF's graph features gated per BEV cell by
  prompt-predicted place (cell position) and content priors, so "left", "25 to 40 m" and
  "approaching" can act where they mean something;
* ``heatmap_prior.py``: :class:`PromptHeatmapPrior` (PHP): a prompt-predicted bias on the
  CenterPoint heatmap logits, linear in the cells' positions and features, attached to a
  detector by ``heatmap_prior=dict(...)`` of ``TextConditioned3DDetector``;
* parts of PHP's read-outs: ``quantities.py`` (the lengths and speeds a prompt names),
  ``motion_discriminant.py`` (a per-word motion discriminant fitted in closed form),
  ``motion_replay.py`` (past training pairs replayed for the motion term's ranking loss).

Importing this package registers the six modules in mmdet3d's ``MODELS``.
"""

from ..layers.bev_position import bev_position_encoding
from .base import BaseFusion, pool_text
from .cross_attention import CrossAttentionFusion
from .ggf import GatedGraphFusion, MultiStageFusion
from .graph import max_relative_aggregate
from .hadamard import HadamardFusion
from .heatmap_prior import PromptHeatmapPrior
from .place import PlaceGatedFusion

__all__ = [
    'max_relative_aggregate',
    'GatedGraphFusion',
    'MultiStageFusion',
    'HadamardFusion',
    'CrossAttentionFusion',
    'PlaceGatedFusion',
    'PromptHeatmapPrior',
    'bev_position_encoding',
    'BaseFusion',
    'pool_text',
]
