"""Checkpoints of models with a frozen pretrained text encoder leave the encoder out (it is
rebuilt from its name or path) and load back exactly; checkpoints that carry it (older ones)
still load; a trainable encoder is saved.

The model is the demo T-RadarNet (packaged MiniLM, frozen) built from its shipped config;
checkpoints go through mmengine's ``save_checkpoint`` / ``load_checkpoint`` on disk.
"""

import pytest
import torch
from mmdet3d.registry import MODELS
from mmengine.registry import init_default_scope
from mmengine.runner import load_checkpoint, save_checkpoint

import t2r_plugin.registration  # noqa: F401  (allowlists mmengine's checkpoint globals)
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from t2r_plugin.errors import FrozenWeightsMismatchError
from t2r_plugin.models.frozen_weights import METADATA_KEY, weights_sha1
from t2r_plugin.testing import load_config

ENCODER = 'text_encoder.encoder.'


@pytest.fixture(scope='module')
def model_cfg():
    init_default_scope('mmdet3d')
    return load_config(config_file(DEMO_CONFIG)).model


def build(model_cfg, seed=0, **text_encoder):
    torch.manual_seed(seed)
    cfg = model_cfg.copy()
    cfg.text_encoder = dict(cfg.text_encoder, **text_encoder)
    model = MODELS.build(cfg)
    model.init_weights()
    return model


def same_weights(a, b):
    sa, sb = a.state_dict(keep_vars=False), b.state_dict(keep_vars=False)
    return list(sa) == list(sb) and all(torch.equal(sa[k], sb[k]) for k in sa)


def full_state_dict(model):
    """The state dict as before slim checkpoints: with the encoder's weights."""
    sd = model.state_dict()
    sd.update(model.text_encoder.encoder.state_dict(prefix=ENCODER))
    return sd


def test_frozen_encoder_is_left_out_and_recorded(model_cfg, tmp_path):
    model = build(model_cfg)
    sd = model.state_dict()
    assert not any(k.startswith(ENCODER) for k in sd)
    assert any(k.startswith('text_fusion.') for k in sd)
    record = sd._metadata['text_encoder'][METADATA_KEY]
    assert record['submodule'] == 'encoder'
    assert record['source'] == model.text_encoder.model_name_or_path
    assert record['sha1'] == weights_sha1(model.text_encoder.encoder)
    kept = sum(v.numel() for v in sd.values())
    encoder = sum(p.numel() for p in model.text_encoder.encoder.parameters())
    assert encoder > 20_000_000 and kept < encoder  # MiniLM is most of the demo model

    slim, full = tmp_path / 'slim.pth', tmp_path / 'full.pth'
    save_checkpoint(sd, str(slim))
    save_checkpoint(full_state_dict(model), str(full))
    assert slim.stat().st_size < full.stat().st_size / 4


def test_slim_checkpoints_load_exactly(model_cfg, tmp_path):
    trained = build(model_cfg, seed=1)
    path = tmp_path / 'slim.pth'
    save_checkpoint(trained.state_dict(), str(path))
    fresh = build(model_cfg, seed=2)
    assert not same_weights(fresh, trained)
    load_checkpoint(fresh, str(path), map_location='cpu', strict=True)
    assert same_weights(fresh, trained)
    # plain torch, strict: the rebuilt encoder weights fill the keys in
    other = build(model_cfg, seed=3)
    result = other.load_state_dict(trained.state_dict(), strict=True)
    assert not result.missing_keys and not result.unexpected_keys
    assert same_weights(other, trained)


def test_older_checkpoints_with_the_encoder_still_load(model_cfg, tmp_path):
    trained = build(model_cfg, seed=1)
    path = tmp_path / 'old.pth'
    save_checkpoint(full_state_dict(trained), str(path))
    fresh = build(model_cfg, seed=2)
    load_checkpoint(fresh, str(path), map_location='cpu', strict=True)
    assert same_weights(fresh, trained)
    # the loaded encoder equals the rebuilt one: the next checkpoint is slim again
    assert not any(k.startswith(ENCODER) for k in fresh.state_dict())


def test_encoder_weights_that_differ_from_the_rebuilt_ones_are_kept(model_cfg, tmp_path):
    trained = build(model_cfg, seed=1)
    sd = full_state_dict(trained)
    key = next(k for k in sd if k.startswith(ENCODER) and sd[k].is_floating_point())
    sd[key] = sd[key] + 0.5
    fresh = build(model_cfg, seed=2)
    fresh.load_state_dict(sd, strict=True)
    resaved = fresh.state_dict()
    assert torch.equal(resaved[key], sd[key])  # not silently replaced by the rebuilt weights
    again = build(model_cfg, seed=3)
    again.load_state_dict(resaved, strict=True)
    assert torch.equal(again.state_dict()[key], sd[key])


def test_a_slim_checkpoint_of_another_encoder_is_refused(model_cfg, tmp_path):
    sd = build(model_cfg).state_dict()
    sd._metadata['text_encoder'][METADATA_KEY]['sha1'] = '0' * 40
    path = tmp_path / 'other.pth'
    save_checkpoint(sd, str(path))
    with pytest.raises(FrozenWeightsMismatchError, match='frozen weights of .encoder.*differ'):
        load_checkpoint(build(model_cfg), str(path), map_location='cpu')


def test_a_trainable_encoder_is_saved(model_cfg):
    model = build(model_cfg, frozen=False)
    sd = model.state_dict()
    assert sum(k.startswith(ENCODER) for k in sd) == len(model.text_encoder.encoder.state_dict())
    assert METADATA_KEY not in sd._metadata['text_encoder']
