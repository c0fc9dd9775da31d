"""Text/point-cloud fusion: Gated Graph Fusion and the paper's baselines."""
from .baselines import CrossAttentionFusion, HadamardFusion
from .ggf import GatedGraphFusion, MultiStageFusion, pool_text
from .graph import max_relative_aggregate

__all__ = [
    'max_relative_aggregate', 'GatedGraphFusion', 'MultiStageFusion', 'HadamardFusion',
    'CrossAttentionFusion', 'pool_text'
]
