"""The paper's text encoders (ALBERT, and RoBERTa of the ablation) through ``HFTextEncoder``.

The real transformers code paths run offline on tiny models of the same families (session
fixtures ``tiny_albert`` / ``tiny_roberta``: random weights, a SentencePiece / byte-level BPE
tokenizer trained on the spot, written with ``save_pretrained`` and loaded by path).
"""

import pytest
import torch
from huggingface_hub import constants
from transformers.utils import hub as transformers_hub

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.models import HFTextEncoder, masked_max_pool, masked_mean_pool
from t2r_plugin.models.text_encoders import OFFLINE_CONFIG, PAPER_TEXT_MODEL, resolve_text_model
from t2r_plugin.testing import TINY_TEXT_CORPUS

PROMPTS = [
    'the car on the left moving away from us',
    'a pedestrian about 10 meters ahead',
    'the car on the left moving away from us',
    ' '.join(TINY_TEXT_CORPUS),  # far beyond 30 tokens
]
#: family -> (model class, tokenizer class, first token, last token, padding token)
FAMILIES = {
    'albert': ('AlbertModel', 'AlbertTokenizer', '[CLS]', '[SEP]', '<pad>'),
    'roberta': ('RobertaModel', 'RobertaTokenizer', '<s>', '</s>', '<pad>'),
}


@pytest.fixture(params=sorted(FAMILIES))
def family(request):
    """(family name, tiny model folder)."""
    return request.param, request.getfixturevalue(f'tiny_{request.param}')


def reference(folder, prompts, max_length=30):
    """Ids, mask and outputs of plain transformers on the same folder."""
    from transformers import AutoModel, AutoTokenizer

    tok = AutoTokenizer.from_pretrained(str(folder))
    enc = tok(
        prompts, padding='max_length', truncation=True, max_length=max_length, return_tensors='pt'
    )
    model = AutoModel.from_pretrained(str(folder)).eval()
    with torch.no_grad():
        out = model(input_ids=enc['input_ids'], attention_mask=enc['attention_mask'])
    return tok, enc, out


def test_loads_the_family_by_path_with_its_own_tokenizer(family):
    name, folder = family
    model_cls, tok_cls, first, last, pad = FAMILIES[name]
    enc = HFTextEncoder(str(folder), max_length=30)
    assert type(enc.encoder).__name__ == model_cls
    # transformers 4 names its tokenizers-backed classes ...Fast; 5 has only those, unsuffixed
    assert type(enc.tokenizer.tokenizer).__name__.removesuffix('Fast') == tok_cls
    assert enc.out_channels == 32

    ids, mask = enc.tokenizer(PROMPTS, torch.device('cpu'))
    tok, ref, _ = reference(folder, PROMPTS)
    assert torch.equal(ids, ref['input_ids'])
    assert torch.equal(mask, ref['attention_mask'].bool())
    assert ids.shape == mask.shape == (4, 30)
    lengths = mask.sum(1)
    for row, n in zip(ids.tolist(), lengths.tolist(), strict=True):
        pieces = tok.convert_ids_to_tokens(row)
        assert pieces[0] == first and pieces[n - 1] == last  # special tokens around the prompt
        assert all(p == pad for p in pieces[n:])  # padding at the end, masked out
        assert tok.unk_token_id not in row[1 : n - 1]  # the corpus words are in the vocabulary
    assert torch.equal(mask, torch.arange(30)[None] < lengths[:, None])
    assert lengths[0] == lengths[2] and lengths[1] < 30 and lengths[3] == 30


def test_prompts_are_truncated_to_30_tokens(family):
    name, folder = family
    enc = HFTextEncoder(str(folder), max_length=30)
    long_prompt = PROMPTS[3]
    ids, mask = enc.tokenizer([long_prompt], torch.device('cpu'))
    tok = enc.tokenizer.tokenizer
    full = tok(long_prompt)['input_ids']
    assert len(full) > 60  # the prompt is really long
    assert bool(mask.all()) and ids.shape == (1, 30)
    # The first 28 pieces of the prompt, then the closing special token.
    assert ids[0, :29].tolist() == full[:29]
    assert ids[0, 29].item() == full[-1] == tok.sep_token_id
    feats = enc([long_prompt])
    assert feats.tokens.shape == (1, 30, 32) and feats.mask.shape == (1, 30)


@pytest.mark.parametrize('pooling', HFTextEncoder.POOLINGS)
def test_features_and_pooling_equal_plain_transformers(family, pooling):
    name, folder = family
    enc = HFTextEncoder(str(folder), max_length=30, pooling=pooling)
    feats = enc(PROMPTS)
    _, ref, out = reference(folder, PROMPTS)
    mask = ref['attention_mask'].bool()
    assert torch.allclose(feats.tokens, out.last_hidden_state, atol=1e-5)
    assert torch.equal(feats.mask, mask)
    want = {
        'mean': masked_mean_pool(out.last_hidden_state, mask),
        'max': masked_max_pool(out.last_hidden_state, mask),
        'cls': out.last_hidden_state[:, 0],
        'pooler': out.pooler_output,
    }[pooling]
    assert feats.pooled.shape == (4, 32)
    assert torch.allclose(feats.pooled, want, atol=1e-5)
    # one prompt's features do not depend on the other prompts of its batch
    alone = enc([PROMPTS[1]])
    assert torch.allclose(alone.tokens[0], feats.tokens[1], atol=1e-5)


def test_frozen_by_default_and_trainable_by_flag(family):
    name, folder = family
    frozen = HFTextEncoder(str(folder))
    assert not any(p.requires_grad for p in frozen.parameters())
    frozen.train()
    assert not frozen.encoder.training  # no dropout on frozen features
    assert not frozen(PROMPTS[:2]).tokens.requires_grad

    trainable = HFTextEncoder(str(folder), frozen=False, pooling='pooler')
    trainable.train()
    assert trainable.encoder.training
    before = {k: v.clone() for k, v in trainable.encoder.state_dict().items()}
    opt = torch.optim.SGD([p for p in trainable.parameters() if p.requires_grad], lr=0.1)
    loss = trainable(PROMPTS[:2]).pooled.pow(2).sum()
    loss.backward()
    grads = [p.grad for p in trainable.encoder.parameters() if p.grad is not None]
    assert grads and any(float(g.abs().sum()) > 0 for g in grads)
    opt.step()
    after = trainable.encoder.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    assert not trainable._cache  # trainable features are never cached


def test_paper_model_missing_is_one_line_that_says_what_to_do(tmp_path, monkeypatch):
    # An empty Hugging Face cache and no downloads: the state of a machine without the weights.
    monkeypatch.setattr(constants, 'HF_HUB_CACHE', str(tmp_path / 'hub'))
    monkeypatch.setattr(
        transformers_hub, 'TRANSFORMERS_CACHE', str(tmp_path / 'hub'), raising=False
    )
    monkeypatch.setattr(constants, 'HF_HUB_OFFLINE', True)
    with pytest.raises(FileNotFoundError) as err:
        HFTextEncoder(PAPER_TEXT_MODEL)
    message = str(err.value)
    assert '\n' not in message
    assert repr(PAPER_TEXT_MODEL) in message and str(tmp_path / 'hub') in message
    assert 'model.text_encoder.model_name_or_path=DIR' in message  # a local copy
    assert OFFLINE_CONFIG in message and 'model_name_or_path=None' in message  # offline


def test_hub_ids_are_resolved_as_transformers_does(tiny_albert, tmp_path, monkeypatch):
    # A hub id in the local cache resolves to itself (transformers reads it from the cache).
    from huggingface_hub import snapshot_download  # noqa: F401  (the cache layout's owner)

    cache = tmp_path / 'hub'
    snapshot = cache / 'models--someone--tiny-albert' / 'snapshots' / ('0' * 40)
    snapshot.mkdir(parents=True)
    for f in tiny_albert.iterdir():
        (snapshot / f.name).write_bytes(f.read_bytes())
    (cache / 'models--someone--tiny-albert' / 'refs').mkdir()
    (cache / 'models--someone--tiny-albert' / 'refs' / 'main').write_text('0' * 40)
    monkeypatch.setattr(constants, 'HF_HUB_CACHE', str(cache))
    # transformers 4 copies the cache folder at import (what HF_HUB_CACHE set before it gives)
    monkeypatch.setattr(transformers_hub, 'TRANSFORMERS_CACHE', str(cache), raising=False)
    monkeypatch.setattr(constants, 'HF_HUB_OFFLINE', True)
    assert resolve_text_model('someone/tiny-albert') == 'someone/tiny-albert'
    enc = HFTextEncoder('someone/tiny-albert', cache_size=0)
    assert type(enc.encoder).__name__ == 'AlbertModel'
    by_path = HFTextEncoder(str(tiny_albert), cache_size=0)
    assert torch.equal(enc(PROMPTS[:1]).tokens, by_path(PROMPTS[:1]).tokens)


class CountingServer:
    """A TCP server on 127.0.0.1 that counts connections and closes each at once: a hub
    endpoint that is there but never answers HTTP (what a blocked network looks like)."""

    def __init__(self):
        import socket
        import threading

        self.sock = socket.socket()
        self.sock.bind(('127.0.0.1', 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.url = f'http://127.0.0.1:{self.sock.getsockname()[1]}'
        self.connections = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.connections += 1
            conn.close()

    def close(self):
        self._stop.set()
        self._thread.join()
        self.sock.close()


def run_offline_hub(cache, code, endpoint):
    """``code`` in a fresh process whose hub endpoint is ``endpoint`` (downloads not turned off)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith(('HF_', 'TRANSFORMERS_'))}
    env.update(HF_HUB_CACHE=str(cache), HF_ENDPOINT=endpoint, HF_HUB_DISABLE_TELEMETRY='1')
    return subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, env=env, timeout=300
    )


BUILD = (
    'import t2r_plugin.registration\n'
    'from mmdet3d.registry import MODELS\n'
    "enc = MODELS.build(dict(type='HFTextEncoder', model_name_or_path={name!r}, cache_size=0))\n"
    "print('BUILT', type(enc.encoder).__name__)\n"
)


def test_unreachable_hub_fails_after_one_try_with_the_hint_last(tmp_path):
    """Not cached, hub unreachable, downloads not turned off: one request, then the hint as
    the last line of the output and as an ERROR log record."""
    server = CountingServer()
    try:
        proc = run_offline_hub(tmp_path / 'hub', BUILD.format(name=PAPER_TEXT_MODEL), server.url)
    finally:
        server.close()
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith('FileNotFoundError') and f'{PAPER_TEXT_MODEL!r} not found' in last
    assert f'{server.url} is unreachable' in last and OFFLINE_CONFIG in last
    records = [x for x in (proc.stdout + proc.stderr).splitlines() if ' - ERROR - ' in x]
    assert records and f'Text model {PAPER_TEXT_MODEL!r} not found' in records[0]
    assert server.connections == 1  # one try, no retries


def test_unreachable_hub_still_loads_a_cached_model(tiny_albert, tmp_path):
    cache = tmp_path / 'hub'
    repo = cache / 'models--someone--tiny-albert'
    snapshot = repo / 'snapshots' / ('0' * 40)
    snapshot.mkdir(parents=True)
    for f in tiny_albert.iterdir():
        (snapshot / f.name).write_bytes(f.read_bytes())
    (repo / 'refs').mkdir()
    (repo / 'refs' / 'main').write_text('0' * 40)
    server = CountingServer()
    try:
        proc = run_offline_hub(cache, BUILD.format(name='someone/tiny-albert'), server.url)
    finally:
        server.close()
    assert 'BUILT AlbertModel' in proc.stdout, proc.stderr[-3000:]
    assert server.connections == 1
