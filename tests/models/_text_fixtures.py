"""Synthetic `TextFeatures` for fusion tests (random tokens with a real padding layout)."""
import torch

from t2r_plugin.models import TextFeatures


def random_text(batch: int, channels: int = 16, length: int = 8, seed: int = 0) -> TextFeatures:
    """Random tokens; row i has ``length - i % (length - 1)`` valid tokens (padding after)."""
    gen = torch.Generator().manual_seed(seed)
    tokens = torch.randn(batch, length, channels, generator=gen)
    valid = torch.tensor([length - i % (length - 1) for i in range(batch)])
    mask = torch.arange(length)[None] < valid[:, None]
    return TextFeatures(tokens, mask, tokens.mean(1))


def with_new_padding(text: TextFeatures, seed: int = 1) -> TextFeatures:
    """Same valid tokens, different garbage in the padded positions."""
    gen = torch.Generator().manual_seed(seed)
    noise = torch.randn(text.tokens.shape, generator=gen) * 100
    tokens = torch.where(text.mask[..., None], text.tokens, noise)
    return TextFeatures(tokens, text.mask, text.pooled)
