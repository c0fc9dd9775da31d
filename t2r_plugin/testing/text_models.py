"""Tiny text models: ALBERT / RoBERTa folders that ``HFTextEncoder`` loads by path, offline.

:func:`write_tiny_albert` / :func:`write_tiny_roberta` write random weights and real tokenizers
trained on the spot; :func:`text_model_options` / :func:`use_text_model` swap them into a paper
config.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Dict, List, Union

if TYPE_CHECKING:  # pragma: no cover
    from mmengine.config import Config


# --------------------------------------------------------------------------------------------
# tiny text models (the paper's ALBERT and the RoBERTa ablation, offline)

#: Prompts the tiny tokenizers are trained on: Talk2Radar-style words, so that tokenization
#: splits them into real sub-words.
TINY_TEXT_CORPUS = (
    'the car on the left moving away from us',
    'a pedestrian about 10 meters ahead of the ego vehicle',
    'cyclists approaching fast on the right side of the road at more than 5 m/s',
    'the stationary truck behind the parked car',
    'people walking slowly near the bicycle rack',
    'the closest moving car in front of us',
    'all cyclists riding away from the vehicle on the right',
    'a person standing still between 20 and 30 meters away',
    'the fast car approaching from the left lane',
    'pedestrians crossing the street in front of the ego car',
)


def _tiny_sizes(vocab_size: int, hidden: int, layers: int, max_positions: int) -> Dict[str, int]:
    return dict(
        vocab_size=vocab_size,
        hidden_size=hidden,
        num_hidden_layers=layers,
        num_attention_heads=2,
        intermediate_size=2 * hidden,
        max_position_embeddings=max_positions,
    )


def write_tiny_albert(
    folder: Union[str, Path], hidden: int = 32, layers: int = 2, vocab_size: int = 96, seed: int = 0
) -> Path:
    """Write a tiny ALBERT (random weights) with a real SentencePiece tokenizer.

    The tokenizer is a unigram SentencePiece model trained on `TINY_TEXT_CORPUS`, with ALBERT's
    special pieces (``<pad>`` 0, ``<unk>`` 1, ``[CLS]`` 2, ``[SEP]`` 3, ``[MASK]`` 4), saved as
    ``spiece.model`` and converted by transformers' ``AlbertTokenizer`` as for
    ``albert/albert-base-v2``; the model is ``AlbertModel(AlbertConfig(...))`` with a pooler.

    Args:
        folder: Folder to create (``config.json``, weights, ``spiece.model``, tokenizer files).
        hidden: Hidden width C_t.
        layers: Transformer layers.
        vocab_size: SentencePiece pieces (a soft limit for the small corpus).
        seed: Seed of the random weights.

    Returns:
        ``folder``, to use as ``model_name_or_path``.
    """
    import io

    import sentencepiece as spm
    import torch
    from transformers import AlbertConfig, AlbertModel, AlbertTokenizer

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    model = io.BytesIO()
    spm.SentencePieceTrainer.train(
        sentence_iterator=iter(TINY_TEXT_CORPUS),
        model_writer=model,
        vocab_size=vocab_size,
        model_type='unigram',
        pad_id=0,
        unk_id=1,
        bos_id=-1,
        eos_id=-1,
        control_symbols=['[CLS]', '[SEP]', '[MASK]'],
        hard_vocab_limit=False,
        num_threads=1,
        minloglevel=2,
    )
    (folder / 'spiece.model').write_bytes(model.getvalue())
    tokenizer = AlbertTokenizer.from_pretrained(str(folder))
    tokenizer.save_pretrained(str(folder))
    torch.manual_seed(seed)
    config = AlbertConfig(
        embedding_size=16,
        pad_token_id=tokenizer.pad_token_id,
        **_tiny_sizes(len(tokenizer), hidden, layers, 64),
    )
    AlbertModel(config).save_pretrained(str(folder))
    return folder


def write_tiny_roberta(
    folder: Union[str, Path],
    hidden: int = 32,
    layers: int = 2,
    vocab_size: int = 320,
    seed: int = 0,
) -> Path:
    """Write a tiny RoBERTa (random weights) with a real byte-level BPE tokenizer.

    The BPE is trained with ``tokenizers`` on `TINY_TEXT_CORPUS` (256 byte symbols plus merges,
    RoBERTa's ``<s>`` 0, ``<pad>`` 1, ``</s>`` 2, ``<unk>`` 3, ``<mask>`` 4), written as
    ``vocab.json`` / ``merges.txt`` and loaded by transformers' ``RobertaTokenizer`` as for
    ``FacebookAI/roberta-base``; the model is ``RobertaModel(RobertaConfig(...))`` with a pooler.

    Args:
        folder: Folder to create.
        hidden: Hidden width C_t.
        layers: Transformer layers.
        vocab_size: BPE vocabulary size.
        seed: Seed of the random weights.

    Returns:
        ``folder``, to use as ``model_name_or_path``.
    """
    import torch
    from tokenizers import ByteLevelBPETokenizer
    from transformers import RobertaConfig, RobertaModel, RobertaTokenizer

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    bpe = ByteLevelBPETokenizer()
    bpe.train_from_iterator(
        list(TINY_TEXT_CORPUS),
        vocab_size=vocab_size,
        min_frequency=1,
        special_tokens=['<s>', '<pad>', '</s>', '<unk>', '<mask>'],
        show_progress=False,
    )
    bpe.save_model(str(folder))
    tokenizer = RobertaTokenizer.from_pretrained(str(folder))
    tokenizer.save_pretrained(str(folder))
    torch.manual_seed(seed)
    # RoBERTa numbers positions from pad_token_id + 1: 30 tokens need 32 position embeddings.
    config = RobertaConfig(
        pad_token_id=tokenizer.pad_token_id,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        **_tiny_sizes(len(tokenizer), hidden, layers, 64),
    )
    RobertaModel(config).save_pretrained(str(folder))
    return folder


def text_model_options(model_dir: Union[str, Path]) -> List[str]:
    """``--cfg-options`` that make a config's text encoder read ``model_dir``."""
    return [f'model.text_encoder.model_name_or_path={model_dir}']


def use_text_model(cfg: 'Config', model_dir: Union[str, Path]) -> 'Config':
    """Point the ``HFTextEncoder`` of a loaded config at ``model_dir`` (in place).

    What :func:`text_model_options` does on the command line; the way tests build the paper
    configs (ALBERT / RoBERTa by hub id) offline with a tiny model of the same family.

    Raises:
        ValueError: The config's text encoder is not an ``HFTextEncoder``.
    """
    enc = cfg.model.get('text_encoder')
    if enc is None or enc.get('type') != 'HFTextEncoder':
        raise ValueError(f'the config has no HFTextEncoder text encoder: {enc}')
    enc.model_name_or_path = str(model_dir)
    return cfg
