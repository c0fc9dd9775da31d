"""The replay of past training prompts' motion pairs (``motion_replay=`` of the prompt heatmap
prior): the ring buffer, that its loss ranks the motion term the forward adds, and its wiring
into ``TextConditioned3DDetector``'s training step."""

import math

import pytest
import torch
from mmdet3d.registry import MODELS
from torch import nn

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.datasets.distractors import split_distractors
from t2r_plugin.models.text_fusion.heatmap_prior import hashed_word_ids
from t2r_plugin.models.text_fusion.motion_replay import MotionReplay
from t2r_plugin.testing import crop_point_cloud_range, load_config, random_text_features
from tests import REPO
from tests.models._text_detectors import TEXT_CONFIGS
from tests.models.test_heatmap_prior import _motion_objects, build
from tests.models.test_motion_discriminant import PRIOR, _frame


def _add(replay, n_ref, n_dis, words=(3, 4), fill=1.0):
    return replay.add(
        [list(words)],
        torch.full((1, 4), fill),
        [torch.full((n_ref, 2), fill)],
        [torch.full((n_dis, 2), -fill)],
        [torch.zeros(n_ref, dtype=torch.long)],
        [torch.ones(n_dis, dtype=torch.long)],
    )


def test_the_ring_buffer_keeps_the_last_pairs_and_caps_a_prompt_s():
    replay = MotionReplay(
        capacity=5, channels=2, token_channels=4, max_words=3, pairs_per_prompt=4, same_class=False
    )
    assert len(replay) == 0 and replay.sample(8) == {}
    assert _add(replay, 1, 0) == 0  # no distractor: no pair
    assert _add(replay, 1, 2, words=(1, 2, 3, 4)) == 2 and len(replay) == 2
    pairs = replay.sample(16)
    assert pairs['words'].shape == (16, 3) and pairs['word_mask'].all()  # the first 3 words
    assert (pairs['referent'] == 1).all() and (pairs['distractor'] == -1).all()
    assert (pairs['referent_label'] == 0).all() and (pairs['distractor_label'] == 1).all()
    assert _add(replay, 3, 3, words=(7,), fill=2.0) == 4  # 9 pairs, 4 kept
    assert len(replay) == 5  # full: the oldest overwritten
    stored = replay.referent[:, 0].tolist()
    assert stored.count(2.0) == 4 and stored.count(1.0) == 1
    assert replay.word_mask[replay.referent[:, 0] == 2.0].sum(1).tolist() == [1] * 4
    # not part of a checkpoint: a training run's replay, not a model's
    assert not any(k in replay.state_dict() for k in ('referent', 'words', 'count'))
    with pytest.raises(ValueError, match='must be positive'):
        MotionReplay(capacity=0, channels=2, token_channels=4)


def test_by_default_a_referent_is_paired_with_the_distractors_of_its_class_only():
    replay = MotionReplay(capacity=8, channels=2, token_channels=4)
    added = replay.add(
        [[1]],
        torch.zeros(1, 4),
        [torch.ones(2, 2)],
        [torch.tensor([[0.0, 0.0], [5.0, 5.0], [7.0, 7.0]])],
        [torch.tensor([2, 0])],
        [torch.tensor([0, 2, 1])],
    )
    assert added == 2  # (car, car) and (pedestrian, pedestrian)
    kept = sorted(
        zip(replay.referent_label[:2].tolist(), replay.distractor[:2, 0].tolist(), strict=True)
    )
    assert kept == [(0, 0.0), (2, 5.0)]
    assert _add(replay, 1, 1) == 0  # classes 0 against 1: no pair


@pytest.mark.parametrize('place', [False, True])
def test_the_replay_loss_ranks_the_motion_term_the_forward_adds(place):
    """A stored pair's scores are the motion term (with ``place``, plus the place term) the
    forward adds at the two objects' cells for the same prompt: the loss is softplus of their
    difference, and it trains the motion coefficients, the words' own rows and the encoder
    (and the place coefficients)."""
    torch.manual_seed(0)
    kw = dict(
        n=1,
        suppress=None,
        word_buckets=64,
        motion_map=dict(kernel=3, extremes=True, extremes_kernel=7),
        motion_encoder=dict(hidden=8, features=4),
        motion_replay=dict(capacity=16, batch=8, loss_weight=2.0, place=place),
    )
    prior = build(**kw)
    nn.init.normal_(prior.w_motion.weight, std=0.3)
    nn.init.normal_(prior.word_coefficients.weight, std=0.3)
    if place:  # the bias is the place and motion terms: both must be in the replay's scores
        nn.init.normal_(prior.w_place.weight, std=0.3)
    else:  # the bias is the motion term alone
        prior.word_coefficients.weight.data.view(64, 1, -1)[:, :, : prior.num_position] = 0
    cloud, cells = _motion_objects([0.0, 1.0, 4.0])
    text = random_text_features(1)
    prompt = ['the cars crossing the road']
    x = torch.zeros(1, 8, 16, 16)
    prior.train()
    prior(x, text, prompt, [cloud])  # batch statistics into the running ones
    motion, words, p = prior.last_motion_observation
    assert words == [hashed_word_ids(prompt[0], 64)] and p.shape == (1, prior.w_motion.in_features)
    prior.eval()
    with torch.no_grad():
        bias = prior(x, text, prompt, [cloud])[0, 0]
    (r_row, r_col), (d_row, d_col) = cells[1], cells[2]
    maps = motion[0]
    if place:  # a cell's motion channels, then its position encoding
        maps = torch.cat([maps, prior.position_encoding(16, 16, maps.device)])
    assert prior.motion_replay.referent.shape[1] == len(maps)
    prior.motion_replay.add(
        words,
        p,
        [maps[:, r_row, r_col][None]],
        [maps[:, d_row, d_col][None]],
        [torch.zeros(1, dtype=torch.long)],
        [torch.zeros(1, dtype=torch.long)],
    )
    prior.train()
    loss = prior.motion_replay_loss()
    expected = 2.0 * nn.functional.softplus(bias[d_row, d_col] - bias[r_row, r_col])
    assert loss.item() == pytest.approx(expected.item(), rel=1e-4)
    loss.backward()
    for module in (prior.w_motion, prior.word_coefficients, prior.motion_encoder[0]):
        assert module.weight.grad.abs().sum() > 0
    assert (prior.w_place.weight.grad is not None) == place
    assert math.isfinite(loss.item())
    with pytest.raises(ValueError, match='motion_replay needs motion_map'):
        build(motion_replay=dict())
    with pytest.raises(ValueError, match='batch >= 1'):
        build(motion_replay=dict(batch=0), motion_map=dict(kernel=3))
    with pytest.raises(ValueError, match='motion_replay:.*unexpected keyword'):
        build(motion_replay=dict(size=8), motion_map=dict(kernel=3))


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_detector_fills_the_replay_and_adds_its_loss():
    """A training step adds the sample's (referent, distractor) pairs of one class (the
    referent car against the distractor car, not the pedestrian) and the replay's ranking
    loss, which reaches the motion coefficients."""
    cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
    pcr = crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
    prior_cfg = {k: v for k, v in PRIOR.items() if k != 'motion_discriminant'}
    cfg.model.referent_loss = dict(loss_weight=1.0)
    cfg.model.heatmap_prior = dict(
        prior_cfg, point_cloud_range=pcr, motion_replay=dict(capacity=64, batch=16)
    )
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    prior = model.heatmap_prior
    points, sample = _frame(cfg, pcr, 'the car approaching us')
    model.train()
    data = model.data_preprocessor(dict(inputs=dict(points=[points]), data_samples=[sample]), True)
    referents, distractors = split_distractors(data['data_samples'][0].gt_instances_3d)
    assert len(referents) == 1 and len(distractors) == 2
    losses = model.loss(data['inputs'], data['data_samples'])
    # the referent car against the distractor car; not against the pedestrian
    assert len(prior.motion_replay) == 1 and prior.last_motion_observation is None
    assert prior.motion_replay.distractor_label[0] == prior.motion_replay.referent_label[0] == 2
    # coefficients 0 at the first step: every score 0, the loss log 2
    assert losses['loss_prior_motion_replay'].item() == pytest.approx(math.log(2), rel=1e-5)
    sum(v for k, v in losses.items() if 'loss' in k).backward()
    assert prior.w_motion.weight.grad.abs().sum() > 0
    model.loss(data['inputs'], data['data_samples'])
    assert len(prior.motion_replay) == 2
    # with place: the stored cells hold the position encoding after the motion channels,
    # the encoding at the objects' own cells (the referent car and the distractor car)
    cfg.model.heatmap_prior.motion_replay = dict(capacity=64, batch=16, place=True)
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    prior = model.heatmap_prior
    model.train()
    model.loss(data['inputs'], data['data_samples'])
    m, stored = prior.num_motion, prior.motion_replay
    assert stored.referent.shape[1] == m + prior.num_position and len(stored) == 1
    head = model._prior_head
    grid, factor = head.train_cfg['grid_size'], head.train_cfg['out_size_factor']
    h, w = grid[1] // factor, grid[0] // factor  # the head's map: rows along y
    encoding = prior.position_encoding(h, w, stored.referent.device)
    gts = [referents[referents.labels_3d == 2], distractors[distractors.labels_3d == 2]]
    for vector, gt in zip((stored.referent[0], stored.distractor[0]), gts, strict=True):
        row, col, _ = model._object_cells(gt, head.train_cfg, h, w, encoding.device)
        assert torch.allclose(vector[m:], encoding[:, row[0], col[0]])
