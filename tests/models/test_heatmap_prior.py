"""PromptHeatmapPrior (PHP): shapes, gradients from the first step, that its place prior moves
the answer between a "left" and a "right" prompt on a hand-built BEV map, and its attachment
to a CenterPoint detector's heatmaps (``heatmap_prior=`` of ``TextConditioned3DDetector``)."""

import pytest
import torch
from mmdet3d.registry import MODELS
from mmengine.optim import OptimWrapper
from torch import nn

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.models import TextFeatures
from t2r_plugin.models.layers.radar_motion import radar_motion_map
from t2r_plugin.models.text_fusion import PromptHeatmapPrior
from t2r_plugin.models.text_fusion.heatmap_prior import hashed_word_ids
from t2r_plugin.testing import (
    crop_point_cloud_range,
    load_config,
    model_point_features,
    random_text_features,
    synthetic_frame,
)
from tests import REPO
from tests.models._text_detectors import TEXT_CONFIGS

PCR = [0, -25.6, -3, 51.2, 25.6, 2]


def build(c: int = 8, ct: int = 16, n: int = 3, **kw) -> PromptHeatmapPrior:
    prior = MODELS.build(
        dict(
            type='PromptHeatmapPrior',
            in_channels=c,
            text_channels=ct,
            num_classes=n,
            point_cloud_range=PCR,
            **kw,
        )
    )
    prior.init_weights()
    return prior


def test_shapes_and_gradients_from_the_first_step():
    prior = build(token_channels=12, content_channels=5)
    x = torch.randn(3, 8, 10, 12, requires_grad=True)
    text = random_text_features(3)
    bias = prior(x, text)
    assert bias.shape == (3, 3, 10, 12)
    assert not bias.any()  # the coefficient maps start at zero: no bias
    bias.square().add(bias).sum().backward()
    # the bias is added to the logits: its coefficient maps get a gradient at once (PGF's
    # place path, behind a zero-initialised gate, does not)
    for layer in (prior.w_place, prior.w_content, prior.w_bias):
        assert layer.weight.grad.abs().sum() > 0
    prior.zero_grad()
    x.grad = None
    for layer in (prior.w_place, prior.w_content, prior.w_bias):
        nn.init.normal_(layer.weight, std=0.1)  # as after the first steps
    prior(x, text).square().mean().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    missing = [n for n, p in prior.named_parameters() if p.grad is None or not p.grad.any()]
    assert not missing, missing
    # any grid size: the position encoding is built for the map it gets
    assert prior(torch.randn(2, 8, 5, 7), random_text_features(2)).shape == (2, 3, 5, 7)


def test_padding_tokens_do_not_change_the_bias():
    prior = build().eval()
    nn.init.normal_(prior.w_place.weight, std=0.1)
    x = torch.randn(2, 8, 6, 6)
    text = random_text_features(2)
    mask = text.mask.clone()
    mask[:, -2:] = False
    padded = TextFeatures(text.tokens.clone(), mask, text.pooled)
    changed = TextFeatures(text.tokens.clone(), mask, text.pooled)
    changed.tokens[:, -2:] = 100.0
    with torch.no_grad():
        assert torch.allclose(prior(x, padded), prior(x, changed))
        other = TextFeatures(text.tokens.flip(0), text.mask.flip(0), text.pooled.flip(0))
        assert not torch.allclose(prior(x, text), prior(x, other))


def test_word_table_reads_the_prompts_words():
    prior = build(word_buckets=64)
    nn.init.normal_(prior.w_place.weight, std=0.1)
    x = torch.randn(2, 8, 6, 6)
    text = random_text_features(1).index_select(torch.tensor([0, 0]))  # the same tokens twice
    with torch.no_grad():
        bias = prior(x, text, ['the cars on the left', 'the cars on the right'])
        assert not torch.allclose(bias[0], bias[1])  # only the words differ
        same = prior(x, text, ['the cars on the left', 'The cars on the LEFT!'])
        assert torch.allclose(same[0], same[1])  # case and punctuation are not words
    assert hashed_word_ids('on the left', 64) == hashed_word_ids('On the left.', 64)
    assert len(hashed_word_ids('between 5 and 15 m', 4096)) == 5 + 4  # words and pairs
    assert hashed_word_ids('', 8) == [0]
    with pytest.raises(ValueError, match='needs the prompts'):
        prior(x, text)
    loss = prior(x, text, ['left', 'right']).sum()
    loss.backward()
    assert prior.words.weight.grad.abs().sum() > 0
    # each word's own coefficients: zero at the start, a gradient on the rows of the words
    # of the prompts only
    grad = prior.word_coefficients.weight.grad
    assert not prior.word_coefficients.weight.any() and grad.abs().sum() > 0
    used = set(hashed_word_ids('left', 64) + hashed_word_ids('right', 64))
    assert {int(i) for i in grad.abs().sum(1).nonzero()} == used


@pytest.mark.parametrize(
    'kw, match',
    [
        (dict(point_cloud_range=[0, 0, 0, 0, 1, 1]), 'point_cloud_range'),
        (dict(point_cloud_range=[0, 1, 2]), 'point_cloud_range'),
        (dict(num_classes=0), 'positive'),
        (dict(token_channels=0), 'positive'),
        (dict(x_step=0), 'positive'),
        (dict(loss_weight=-1.0), 'loss_weight'),
        (dict(word_buckets=-1), 'word_buckets'),
        (dict(quantity_buckets=-1), 'quantity_buckets'),
        (dict(max_quantities=0), 'max_quantities'),
        (dict(motion_map=dict(kernel=2)), 'kernel'),
        (dict(suppress='below-zero'), 'set loss_weight=0'),
        (dict(suppress='below'), 'suppress must be one of'),
        (dict(keep_slope=0.0), 'keep_slope'),
        (dict(best_margin=-1.0), 'best_margin'),
        (dict(candidate_score=1.0), 'candidate_score'),
        (dict(peak_window=2), 'peak_window'),
        (dict(test_best_margin=-1.0), 'test_best_margin'),
        (dict(peak_window=0), 'peak_window'),
        (
            dict(gate_loss_weight=1.0),
            "gate_loss_weight and gate_answer_weight are losses of suppress='gate'",
        ),
        (dict(suppress='gate', loss_weight=0.0, gate_loss_weight=-1.0), 'gate_loss_weight'),
        (dict(suppress='gate', loss_weight=0.0), 'needs gate_loss_weight > 0'),
        (dict(gate_negative_score=1.0), 'gate_negative_score'),
        (dict(gate_negatives=0), 'gate_negatives'),
        (dict(gate_power=0.0), 'gate_power'),
        (dict(test_scale=-1.0), 'test_scale must be >= 0'),
        (dict(standardize_motion=True), 'standardize_motion needs motion_map'),
        (dict(loss_weight=0.0, detach_head=True), 'detach_head needs base_loss_weight > 0'),
        (
            dict(
                suppress='gate',
                loss_weight=0.0,
                gate_loss_weight=1.0,
                base_loss_weight=1.0,
                detach_head=True,
            ),
            'detach_head needs',
        ),
    ],
)
def test_bad_arguments_are_clear_errors(kw, match):
    args = dict(in_channels=8, text_channels=16, num_classes=3, point_cloud_range=PCR)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        PromptHeatmapPrior(**args)


def test_a_prior_suppressing_below_its_best_only_lowers_the_heatmap():
    additive = build(word_buckets=64)
    suppress = build(word_buckets=64, suppress='below-best', loss_weight=0.0)
    with torch.no_grad():
        for layer in (additive.w_place, additive.w_content, additive.w_bias):
            nn.init.normal_(layer.weight, std=0.5)
            nn.init.normal_(layer.bias, std=0.5)
        nn.init.normal_(additive.word_coefficients.weight, std=0.5)
    suppress.load_state_dict(additive.state_dict())
    additive.eval(), suppress.eval()
    x, text = torch.randn(2, 8, 10, 12), random_text_features(2)
    prompts = ['the car on the left', 'the pedestrians on the right']
    bias = additive(x, text, prompts)
    out = suppress(x, text, prompts)
    assert bias.max() > 0.5  # the additive bias raises some cells
    assert (out <= 0).all()  # the suppressing one never does
    for i in range(2):  # the same map, shifted so that its most likely cell and class get 0
        assert torch.allclose(out[i], bias[i] - bias[i].max(), atol=1e-6)
        assert out[i].max() == 0
    # linear below its maximum: a cell's gradient does not fade as the cell is suppressed
    x.requires_grad_(False)
    g = torch.zeros_like(out)
    g[0, 1, 3, 4] = 1.0
    suppress.zero_grad()
    suppress(x, text, prompts).backward(g)
    assert suppress.w_place.weight.grad.abs().sum() > 0


def test_a_gating_prior_multiplies_the_head_s_probability_by_a_gate():
    """``suppress='gate'``: ``log σ(bias + gate_init)``, never above 0, about 0 where the
    bias is large, and each cell by its own bias (not relative to the prompt's best)."""
    additive = build(word_buckets=64)
    gate = build(
        word_buckets=64, suppress='gate', loss_weight=0.0, gate_init=3.0, gate_loss_weight=1.0
    )
    with torch.no_grad():
        for layer in (additive.w_place, additive.w_content, additive.w_bias):
            nn.init.normal_(layer.weight, std=0.5)
            nn.init.normal_(layer.bias, std=0.5)
    gate.load_state_dict(additive.state_dict())
    additive.eval(), gate.eval()
    x, text = torch.randn(2, 8, 10, 12), random_text_features(2)
    prompts = ['the car on the left', 'the pedestrians on the right']
    bias, out = additive(x, text, prompts), gate(x, text, prompts)
    assert torch.allclose(out, torch.nn.functional.logsigmoid(bias + 3.0), atol=1e-6)
    assert (out < 0).all() and out.max() > -0.05  # a cell the prompt fits keeps its score
    # at the start (zero bias) the gate is σ(3) = 0.95 everywhere
    fresh = build(suppress='gate', loss_weight=0.0, gate_loss_weight=1.0)
    assert torch.allclose(fresh(x, text), torch.full((2, 3, 10, 12), -0.04859), atol=1e-4)
    # gate_power: the gate to that power
    gate.gate_power = 2.0
    assert torch.allclose(gate(x, text, prompts), 2 * out, atol=1e-6)
    gate.gate_power = 1.0
    # in training the output passes no gradient (the gate learns from its own loss, on the
    # logits it keeps for the detector)
    gate.train()
    out = gate(x, text, prompts)
    assert not out.requires_grad and gate.last_gate_logits.requires_grad
    assert torch.allclose(out, torch.nn.functional.logsigmoid(gate.last_gate_logits))


def test_a_suppressing_prior_is_relative_to_the_heads_best_candidate():
    prior = build(suppress='below-best', loss_weight=0.0, candidate_score=0.2)
    with torch.no_grad():
        nn.init.normal_(prior.w_place.weight, std=0.5)
        nn.init.normal_(prior.w_place.bias, std=0.5)
    prior.eval()
    x, text = torch.randn(1, 8, 10, 12), random_text_features(1)
    raw = build(suppress='below-best', loss_weight=0.0)
    raw.load_state_dict(prior.state_dict())
    bias = raw(x, text)  # the bias less its global maximum (a shift: cancels below)
    heatmap = torch.full((1, 3, 10, 12), -5.0)
    heatmap[0, 1, 4, 5] = 0.0  # one candidate: probability 0.5 >= 0.2
    heatmap[0, 2, 7, 7] = -1.5  # probability 0.18: not a candidate
    out = prior(x, text, heatmap=heatmap)
    assert (out <= 0).all()
    assert out[0, 1, 4, 5] == 0  # the best candidate keeps the head's score
    # every other cell is lowered by its bias below the candidate's (0 where it is higher)
    want = (bias - bias[0, 1, 4, 5]).clamp(max=0)
    assert torch.allclose(out, want, atol=1e-5)
    # no candidate at all: relative to the largest bias, as without a heatmap or without
    # candidate_score (the default)
    none = prior(x, text, heatmap=torch.full((1, 3, 10, 12), -5.0))
    assert torch.allclose(none, prior(x, text), atol=1e-6)
    assert torch.allclose(raw(x, text, heatmap=heatmap), bias)
    with pytest.raises(ValueError, match='heatmap'):
        prior(x, text, heatmap=torch.zeros(1, 2, 10, 12))
    # with a margin, cells within it of the best candidate keep the head's score too
    margin = build(suppress='below-best', loss_weight=0.0, candidate_score=0.2, best_margin=1.0)
    margin.load_state_dict(prior.state_dict())
    margin.eval()
    wide = margin(x, text, heatmap=heatmap)
    assert torch.allclose(wide, (bias - bias[0, 1, 4, 5] + 1.0).clamp(max=0), atol=1e-5)
    assert (wide == 0).sum() > (out == 0).sum()


def test_a_test_margin_keeps_near_best_cells_in_eval_mode_only():
    prior = build(suppress='below-best', loss_weight=0.0, test_best_margin=2.0)
    with torch.no_grad():
        nn.init.normal_(prior.w_place.weight, std=0.5)
        nn.init.normal_(prior.w_place.bias, std=0.5)
    x, text = torch.randn(1, 8, 10, 12), random_text_features(1)
    plain = build(suppress='below-best', loss_weight=0.0)
    plain.load_state_dict(prior.state_dict())
    prior.train(), plain.train()
    assert torch.equal(prior(x, text), plain(x, text))  # trained without a margin
    prior.eval(), plain.eval()
    below = plain(x, text)  # the bias less the prompt's best, <= 0
    assert torch.allclose(prior(x, text), (below + 2.0).clamp(max=0))
    assert (prior(x, text) == 0).sum() > (below == 0).sum()


def test_a_test_scale_multiplies_the_output_in_eval_mode_only():
    prior = build(suppress='below-best', loss_weight=0.0, test_scale=0.5)
    with torch.no_grad():
        nn.init.normal_(prior.w_place.weight, std=0.5)
    x, text = torch.randn(1, 8, 10, 12), random_text_features(1)
    plain = build(suppress='below-best', loss_weight=0.0)
    plain.load_state_dict(prior.state_dict())
    prior.train(), plain.train()
    assert torch.equal(prior(x, text), plain(x, text))
    prior.eval(), plain.eval()
    assert (plain(x, text) < 0).any()
    assert torch.allclose(prior(x, text), 0.5 * plain(x, text))
    prior.test_scale = 0.0  # the head's answer alone
    assert not prior(x, text).any()


def test_with_peak_windows_the_prior_moves_scores_but_not_an_objects_peak():
    """A bias rising along x across an object would move its heatmap peak to a neighbour cell
    (where the box is decoded from a regression trained at the centre); taken at the head's
    peak of each 3 x 3 window, it changes the object's score and keeps its peak cell."""
    peaks = build(suppress='below-best', loss_weight=0.0, peak_window=3)
    assert peaks.reads_heatmap and not build().reads_heatmap
    peaks.eval()
    x, text = torch.randn(1, 8, 10, 12), random_text_features(1)
    # a bias rising 0.9 logit a cell along x
    ramp = (0.9 * torch.arange(12.0) - 10)[None, None, None, :].expand(1, 3, 10, 12)
    heatmap = torch.full((1, 3, 10, 12), -6.0)
    blob = torch.tensor([[-1.0, -0.5, -1.0], [-0.5, 0.0, -0.5], [-1.0, -0.5, -1.0]])
    heatmap[0, 0, 3:6, 4:7] = blob  # one object, peak at row 4, column 5
    out = peaks._at_peaks(ramp, heatmap)
    assert ((heatmap + ramp)[0, 0].argmax() % 12) == 6  # the raw ramp moves the peak right
    final = heatmap + out
    assert final[0, 0].argmax() == 4 * 12 + 5  # taken at the peaks, it stays
    assert out[0, 0, 4, 5] == ramp[0, 0, 4, 5]  # the object's score moves by its own bias
    assert torch.equal(out[0, 0, 3:6, 4:7], ramp[0, 0, 4, 5].expand(3, 3))
    # in forward: the same gather, of the suppressed bias
    with torch.no_grad():
        nn.init.normal_(peaks.w_place.weight, std=0.5)
    bias = peaks(x, text, heatmap=heatmap)
    raw = build(suppress='below-best', loss_weight=0.0)
    raw.load_state_dict(peaks.state_dict())
    raw.eval()
    assert torch.equal(bias, peaks._at_peaks(raw(x, text), heatmap))
    with pytest.raises(ValueError, match='peak_window needs'):
        peaks(x, text)


def test_a_prior_suppressing_below_zero_keeps_every_fitting_object():
    additive = build(word_buckets=64)
    with torch.no_grad():
        nn.init.normal_(additive.w_place.weight, std=0.5)
        nn.init.normal_(additive.w_place.bias, std=0.5)
    suppress = build(word_buckets=64, suppress='below-zero', loss_weight=0.0, keep_slope=0.1)
    suppress.load_state_dict(additive.state_dict())
    additive.eval(), suppress.eval()
    x, text = torch.randn(2, 8, 10, 12), random_text_features(2)
    prompts = ['the car on the left', 'the cars']
    bias, out = additive(x, text, prompts), suppress(x, text, prompts)
    assert (bias > 0).any() and (bias < 0).any()
    # lowered by the whole bias where it is negative, raised by a tenth of it elsewhere
    assert torch.equal(out[bias < 0], bias[bias < 0])
    assert torch.allclose(out[bias > 0], 0.1 * bias[bias > 0])
    # a cell the prompt fits still passes a gradient (a distractor there can be lowered)
    g = torch.zeros_like(out)
    g[bias > 0] = 1.0
    suppress.zero_grad()
    suppress(x, text, prompts).backward(g)
    assert suppress.w_place.weight.grad.abs().sum() > 0


def test_wrong_shapes_are_clear_errors():
    prior = build()
    with pytest.raises(ValueError, match=r'\(B, 8, H, W\)'):
        prior(torch.randn(2, 4, 6, 6), random_text_features(2))
    with pytest.raises(ValueError, match='3 prompts'):
        prior(torch.randn(2, 8, 6, 6), random_text_features(3))


def test_place_prior_moves_the_answer_between_left_and_right_prompts():
    """The same object twice, at y = +9.6 m (row 12) and y = -9.6 m (row 3): a shared 1x1
    heatmap conv scores both alike; with PHP's bias, prompt 0 picks the left one and prompt 1
    the right one (prompts differ only in which token feature is on, like "left"/"right")."""
    torch.manual_seed(0)
    c, h, w = 8, 16, 16
    left, right = (12, 8), (3, 8)
    x = _two_objects(c, h, w, left, right)
    tokens = torch.zeros(2, 2, 16)
    tokens[0, :, 0] = 1.0
    tokens[1, :, 1] = 1.0
    text = TextFeatures(tokens, torch.ones(2, 2, dtype=torch.bool), tokens.mean(1))
    prior = build(n=1, norm_cfg=dict(type='GN', num_groups=1))
    plain, logits = _fit(prior, x, text, None, [left, right])
    # the head alone cannot tell the two objects apart, whatever the prompt
    assert plain[0][left] == pytest.approx(plain[0][right].item(), abs=1e-5)
    assert logits[0][left] > logits[0][right] + 2.0  # "left": the left object
    assert logits[1][right] > logits[1][left] + 2.0  # "right": the right object


def test_shared_coefficients_give_every_class_the_same_place_motion_and_quantity_terms():
    prior = build(
        n=3, shared_coefficients=True, word_buckets=64, quantity_buckets=32, motion_map={}
    )
    assert prior.w_place.out_features == prior.num_position  # one set, not one per class
    with torch.no_grad():
        for layer in (
            prior.w_place,
            prior.w_motion,
            prior.w_quantity,
            prior.word_coefficients,
            prior.quantity_coefficients,
        ):
            nn.init.normal_(layer.weight, std=0.1)
    x = torch.randn(2, 8, 6, 6)
    pts = torch.zeros(4, 7)
    pts[:, 0], pts[:, 1], pts[:, 5] = torch.tensor([10.0, 20, 30, 40]), 3.0, -2.0
    prompts = ['the cars on the left closer than 20 m', 'the pedestrians approaching us']
    with torch.no_grad():
        bias = prior(x, random_text_features(2), prompts, [pts, pts])
        assert bias.shape == (2, 3, 6, 6) and bias.abs().sum() > 0
        assert torch.allclose(bias[:, 0], bias[:, 1]) and torch.allclose(bias[:, 0], bias[:, 2])
        nn.init.normal_(prior.w_content.weight, std=0.1)  # the content term stays per class
        bias = prior(x, random_text_features(2), prompts, [pts, pts])
        assert not torch.allclose(bias[:, 0], bias[:, 1])


def _two_objects(c, h, w, first, second):
    """One feature blob at two cells (row, col): a 1x1 head scores both alike."""
    x = torch.zeros(1, c, h, w)
    blob = torch.randn(c, generator=torch.Generator().manual_seed(0)).abs() + 0.5
    for cell in (first, second):
        x[0, :, cell[0], cell[1]] = blob
    return x.expand(2, -1, -1, -1).contiguous()


def _fit(prior, x, text, prompts, targets, points=None, steps=100):
    """Fit ``prior`` plus a 1x1 head to put each prompt's answer on its target cell."""
    c, h, w = x.shape[1:]
    head = nn.Conv2d(c, 1, 1)
    target = torch.zeros(2, 1, h, w)
    weight = torch.ones_like(target)
    for i, cell in enumerate(targets):
        target[i, 0, cell[0], cell[1]] = 1
        for other in targets:
            weight[:, :, other[0], other[1]] = 50.0  # the object cells dominate the loss
    opt = torch.optim.Adam(list(prior.parameters()) + list(head.parameters()), lr=0.02)
    prior.train()
    for _ in range(steps):
        logits = head(x) + prior(x, text, prompts, points)
        loss = nn.functional.binary_cross_entropy_with_logits(logits, target, weight=weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
    prior.eval()
    with torch.no_grad():
        return head(x)[:, 0], (head(x) + prior(x, text, prompts, points))[:, 0]


def test_quantity_steps_move_the_answer_between_depth_bands_they_never_saw():
    """Trained on "between 5 and 15 m" / "between 25 and 40 m" with the same tokens, the
    prior puts "between 25 and 40 m" on the far object; the number terms read the value, so
    the same words at values it never saw ("between 2 and 9 m" vs "between 30 and 45 m") move
    the answer too. Cells are 3.2 m: col 3 is x = 11.2 m, col 10 x = 33.6 m."""
    torch.manual_seed(0)
    c, h, w = 8, 16, 16
    near, far = (8, 3), (8, 10)
    x = _two_objects(c, h, w, near, far)
    text = random_text_features(1).index_select(torch.tensor([0, 0]))
    prior = build(n=1, quantity_buckets=64, norm_cfg=dict(type='GN', num_groups=1))
    for layer in (prior.w_place, prior.w_content):  # number terms only
        layer.requires_grad_(False)
    prompts = ['the cars between 5 and 15 m away', 'the cars between 25 and 40 m away']
    plain, logits = _fit(prior, x, text, prompts, [near, far])
    assert plain[0][near] == pytest.approx(plain[0][far].item(), abs=1e-5)
    assert logits[0][near] > logits[0][far] + 2.0
    assert logits[1][far] > logits[1][near] + 2.0
    with torch.no_grad():
        unseen = prior(
            x, text, ['the cars between 2 and 9 m away', 'the cars between 30 and 45 m away']
        )
    assert unseen[0, 0][near] > unseen[0, 0][far] and unseen[1, 0][far] > unseen[1, 0][near]
    assert prior.quantity_context.weight.requires_grad
    with pytest.raises(ValueError, match=r'needs the\s+prompts'):
        prior(x, text)


@pytest.mark.parametrize('standardize', [False, True])
def test_motion_map_moves_the_answer_between_approaching_and_moving_away(standardize):
    """Two objects alike in every feature and mirrored in position, one approaching (Doppler
    -4 m/s), one moving away (+4 m/s): with the radar motion map (raw or standardised),
    "approaching" picks the first and "moving away" the second; without the points it is a
    clear error."""
    torch.manual_seed(0)
    c, h, w = 8, 16, 16
    a, b = (12, 8), (3, 8)  # rows along y: y = +9.6 m and -9.6 m, x = 27.2 m
    x = _two_objects(c, h, w, a, b)
    tokens = torch.zeros(2, 2, 16)
    tokens[0, :, 0] = 1.0
    tokens[1, :, 1] = 1.0
    text = TextFeatures(tokens, torch.ones(2, 2, dtype=torch.bool), tokens.mean(1))

    def cloud(y, v):
        pts = torch.zeros(6, 7)
        pts[:, 0] = 27.2 + torch.linspace(-0.5, 0.5, 6)
        pts[:, 1] = y
        pts[:, 5] = v
        pts[:, 6] = -(torch.arange(6) % 3).float()
        return pts

    frame = torch.cat([cloud(9.6, -4.0), cloud(-9.6, 4.0)])
    prior = build(
        n=1,
        motion_map=dict(kernel=3),
        standardize_motion=standardize,
        norm_cfg=dict(type='GN', num_groups=1),
    )
    for layer in (prior.w_place, prior.w_content):  # the motion terms only
        layer.requires_grad_(False)
    prompts = ['the cars approaching us', 'the cars moving away from us']
    _plain, logits = _fit(prior, x, text, prompts, [a, b], points=[frame, frame])
    assert logits[0][a] > logits[0][b] + 2.0
    assert logits[1][b] > logits[1][a] + 2.0
    with pytest.raises(ValueError, match='one radar cloud per map'):
        prior(x, text, prompts)
    with pytest.raises(ValueError, match='cloud 0 has shape'):
        prior(x, text, prompts, [torch.zeros(3, 4), torch.zeros(3, 4)])


def test_standardised_motion_channels_are_read_over_the_cells_with_points():
    """``standardize_motion=True``: the motion term reads every channel less its mean over
    the cells whose windows hold a point, over its standard deviation there (the batch's in
    training, the running statistics in eval); cells without points add nothing."""
    torch.manual_seed(0)
    kw = dict(n=1, motion_map=dict(kernel=3, extremes=True, extremes_kernel=5))
    prior = build(standardize_motion=True, **kw)
    m = prior.num_motion
    coef = torch.randn(m)
    prior.w_motion.bias.data.copy_(coef)  # every prompt's motion coefficients: coef
    clouds = []
    for y, v in ((5.0, -4.0), (-8.0, 3.0)):
        pts = torch.zeros(8, 7)
        pts[:, 0], pts[:, 1] = 20.0 + torch.linspace(-1, 1, 8), y
        pts[:, 5] = v + torch.linspace(-0.5, 0.5, 8)
        pts[:, 6] = -(torch.arange(8) % 4).float()
        clouds.append(pts)
    x = torch.randn(2, 8, 16, 16)
    text = random_text_features(2)
    raw = radar_motion_map(clouds, PCR, 16, 16, **kw['motion_map'], velocity_scale=5.0)
    occupied = (raw != 0).any(1)
    cells = raw.permute(0, 2, 3, 1)[occupied]
    assert 10 < cells.shape[0] < 2 * 16 * 16  # some cells with points, most without

    def expected(mean, var):
        z = torch.zeros_like(raw.permute(0, 2, 3, 1))
        z[occupied] = (cells - mean) / torch.sqrt(var + prior.motion_norm.eps)
        return torch.einsum('m,bhwm->bhw', coef, z)[:, None] / m**0.5

    prior.train()
    bias = prior(x, text, None, clouds)
    batch_var = cells.var(0, unbiased=False)
    torch.testing.assert_close(bias, expected(cells.mean(0), batch_var), atol=1e-4, rtol=1e-4)
    assert not bias[~occupied[:, None]].any()
    running = prior.motion_norm
    assert running.num_batches_tracked == 1 and running.running_mean.abs().sum() > 0
    prior.eval()
    with torch.no_grad():
        bias = prior(x, text, None, clouds)
    torch.testing.assert_close(
        bias, expected(running.running_mean, running.running_var), atol=1e-4, rtol=1e-4
    )
    # the same coefficients on the raw channels give another map
    plain = build(**kw).eval()
    plain.w_motion.bias.data.copy_(coef)
    with torch.no_grad():
        assert not torch.allclose(plain(x, text, None, clouds), bias, atol=1e-2)


def test_the_motion_map_s_extremes_are_read_by_the_prompt_and_by_the_speed_steps():
    """``motion_map=dict(extremes=True)``: the prompt's motion coefficients read the three
    extreme channels too, every quantity gets a step at the window's largest cell speed, and
    every parameter gets a gradient."""
    torch.manual_seed(0)
    prior = build(word_buckets=64, quantity_buckets=32, motion_map=dict(kernel=5, extremes=True))
    plain = build(word_buckets=64, quantity_buckets=32, motion_map=dict(kernel=5))
    assert prior.num_motion == plain.num_motion + 3 == 11
    assert prior.w_motion.out_features == 3 * 11  # per class
    assert prior.num_quantity_features == plain.num_quantity_features + 1 == 5
    for name, param in prior.named_parameters():
        if 'weight' in name and not param.any():  # the zero-initialised maps, as after a step
            nn.init.normal_(param, std=0.1)
    cloud = torch.zeros(4, 7)
    cloud[:, 0], cloud[:, 1], cloud[:, 5] = 20.0, 1.0, torch.tensor([4.0, 4.5, -3.0, 0.0])
    x = torch.randn(2, 8, 8, 8)
    bias = prior(x, random_text_features(2), ['cars faster than 3 m/s', 'cars'], [cloud, None])
    assert bias.shape == (2, 3, 8, 8)
    bias.square().mean().backward()
    missing = [n for n, p in prior.named_parameters() if p.grad is None or not p.grad.any()]
    assert not missing, missing


# ------------------------------------------------------------------ attached to a detector
_BUILT = {}


def detector():
    """The text-conditioned CenterPoint-pillar Talk2Radar config (cropped) with PHP."""
    if 'model' not in _BUILT:
        cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
        pcr = crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
        cfg.model.heatmap_prior = dict(
            type='PromptHeatmapPrior',
            point_cloud_range=pcr,
            word_buckets=256,
            quantity_buckets=64,
            motion_map=dict(velocity_column=5, time_column=6),
        )
        torch.manual_seed(0)
        model = MODELS.build(cfg.model)
        model.init_weights()
        _BUILT.update(model=model, cfg=cfg, pcr=pcr)
    return _BUILT['model'], _BUILT['cfg'], _BUILT['pcr']


def _batch(items):
    return dict(inputs=dict(points=[p for p, _ in items]), data_samples=[s for _, s in items])


def _frames(cfg, pcr, prompts):
    return [
        synthetic_frame(pcr, model_point_features(cfg.model), prompt=p, seed=i, label=2, box_dim=7)
        for i, p in enumerate(prompts)
    ]


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_prior_is_added_to_every_task_heatmap():
    model, cfg, pcr = detector()
    head = model.pts_bbox_head
    classes = head.num_classes
    assert model.heatmap_prior.num_classes == sum(classes) == 3
    assert model.heatmap_prior.in_channels == head.in_channels
    model.eval()
    points, sample = _frames(cfg, pcr, ['the car on the left'])[0]
    data = model.data_preprocessor(_batch([(points, sample)]), False)
    outs = []
    hook = head.register_forward_hook(lambda m, a, out: outs.append(out))
    try:
        with torch.no_grad():
            model.predict(data['inputs'], data['data_samples'])
            zero = model.heatmap_prior.w_bias.bias.clone()
            model.heatmap_prior.w_bias.bias.copy_(torch.tensor([0.0, 0.0, 1.5]))
            model.predict(data['inputs'], data['data_samples'])
            model.heatmap_prior.w_bias.bias.copy_(zero)
    finally:
        hook.remove()
    # our hook runs before the one registered here, so outs hold the biased heatmaps; the
    # bias of the third class (the third task) moves that heatmap alone, by exactly 1.5
    (first, second) = outs
    for task in range(len(classes)):
        delta = second[task][0]['heatmap'] - first[task][0]['heatmap']
        want = 1.5 if task == 2 else 0.0
        assert torch.allclose(delta, torch.full_like(delta, want), atol=1e-5), task
        assert torch.equal(second[task][0]['reg'], first[task][0]['reg'])


@pytest.mark.usefixtures('mmdet3d_scope')
def test_a_training_step_trains_the_prior_and_multi_prompt_inference_matches():
    model, cfg, pcr = detector()
    model.train()
    items = _frames(cfg, pcr, ['the car on the left', 'the cars farther than 10 m'])
    prior = model.heatmap_prior
    maps = (prior.w_place, prior.w_content, prior.w_bias)
    before = [layer.weight.detach().clone() for layer in maps]
    optim = OptimWrapper(torch.optim.AdamW(model.parameters(), lr=1e-3))
    log = model.train_step(_batch(items), optim)
    assert torch.isfinite(log['loss'])
    # the prior's own heatmap loss, per task, beside the head's
    prior_losses = [k for k in log if k.endswith('loss_heatmap_prior')]
    assert len(prior_losses) == 3 and all(float(log[k]) > 0 for k in prior_losses)
    # the coefficient maps start at zero and move in the first step (their gradient is
    # direct); the layers behind them get a gradient once they are non-zero
    assert all(w.abs().sum() == 0 for w in before)
    assert all(layer.weight.abs().sum() > 0 for layer in maps)

    model.eval()
    with torch.no_grad():
        nn.init.normal_(model.heatmap_prior.w_place.weight, std=0.05)
    points, sample = items[0]
    prompts = ['the car on the left', 'the car on the right', 'all the cars']
    heatmaps = []
    hook = model.pts_bbox_head.register_forward_hook(
        lambda m, a, out: heatmaps.append(torch.cat([t[0]['heatmap'] for t in out], dim=1))
    )
    try:
        multi = model.predict_prompts(_batch([(points, sample)]), prompts)
        with torch.no_grad():
            for prompt in prompts:
                single = sample.clone()
                single.set_metainfo(dict(prompt=prompt))
                model.test_step(_batch([(points, single)]))
    finally:
        hook.remove()
    assert [r.metainfo['prompt'] for r in multi] == prompts
    # K prompts on one frame get the heatmaps (prior included) of K single-prompt runs
    together, alone = heatmaps[0], torch.cat(heatmaps[1:])
    assert together.shape == alone.shape == (3, 3) + together.shape[2:]
    assert torch.allclose(together, alone, atol=1e-4)
    assert not torch.allclose(together[0], together[1], atol=1e-3)  # the prompts differ


@pytest.mark.usefixtures('mmdet3d_scope')
def test_without_its_own_loss_the_prior_trains_through_the_heatmap_only():
    model, cfg, pcr = detector()
    model.train()
    items = _frames(cfg, pcr, ['the car on the left', 'all the cars'])
    data = model.data_preprocessor(_batch(items), True)
    with_own = model.loss(data['inputs'], data['data_samples'])
    model.heatmap_prior.loss_weight = 0.0
    try:
        without = model.loss(data['inputs'], data['data_samples'])
    finally:
        model.heatmap_prior.loss_weight = 1.0
    assert any(k.endswith('loss_heatmap_prior') for k in with_own)
    assert not any(k.endswith('loss_heatmap_prior') for k in without)
    assert set(with_own) - set(without) == {f'task{t}.loss_heatmap_prior' for t in range(3)}


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_head_s_loss_before_the_prior_trains_the_head_and_not_the_prior():
    """``base_loss_weight``: the head's heatmap loss on its heatmap before the prior; with the
    prior's bias zeroed it equals the head's own loss, and it sends no gradient to the prior."""
    model, cfg, pcr = detector()
    model.train()
    items = _frames(cfg, pcr, ['the car on the left', 'all the cars'])
    data = model.data_preprocessor(_batch(items), True)
    prior = model.heatmap_prior
    prior.base_loss_weight, own = 1.0, prior.loss_weight
    prior.loss_weight = 0.0
    zero = prior.register_forward_hook(lambda module, args, out: out * 0)
    try:
        torch.manual_seed(0)
        zeroed = model.loss(data['inputs'], data['data_samples'])
        zero.remove()
        model.zero_grad()
        losses = model.loss(data['inputs'], data['data_samples'])
        sum(v for k, v in losses.items() if k.endswith('loss_heatmap_base')).backward()
    finally:
        zero.remove()
        prior.base_loss_weight, prior.loss_weight = 0.0, own
    for t in range(3):
        assert torch.allclose(zeroed[f'task{t}.loss_heatmap_base'], zeroed[f'task{t}.loss_heatmap'])
    assert not any(k.endswith('loss_heatmap_prior') for k in losses)
    grads = [p.grad for p in prior.parameters() if p.grad is not None and p.grad.any()]
    assert not grads
    heads = model.pts_bbox_head.task_heads
    assert all(h.heatmap[-1].weight.grad.abs().sum() > 0 for h in heads)


@pytest.mark.usefixtures('mmdet3d_scope')
def test_with_a_detached_head_the_sum_s_losses_train_the_prior_only():
    """``detach_head``: the head's heatmap loss on the sum reaches the prior and not the head's
    heatmap layers; the loss before the prior still trains them; the box regression is as
    before; in eval mode the answer is the same sum."""
    model, cfg, pcr = detector()
    model.train()
    items = _frames(cfg, pcr, ['the car on the left', 'all the cars'])
    data = model.data_preprocessor(_batch(items), True)
    prior = model.heatmap_prior
    own = prior.loss_weight
    prior.loss_weight, prior.base_loss_weight, prior.detach_head = 0.0, 1.0, True
    heads = model.pts_bbox_head.task_heads
    try:
        with torch.no_grad():  # a bias that depends on the place, so the sum's loss reaches it
            nn.init.normal_(prior.w_place.weight, std=0.05)
        model.zero_grad()
        losses = model.loss(data['inputs'], data['data_samples'])
        sum(v for k, v in losses.items() if k.endswith('.loss_heatmap')).backward(retain_graph=True)
        assert all(
            h.heatmap[-1].weight.grad is None or not h.heatmap[-1].weight.grad.any() for h in heads
        )
        assert prior.w_place.weight.grad.abs().sum() > 0
        model.zero_grad()
        sum(v for k, v in losses.items() if k.endswith('loss_heatmap_base')).backward(
            retain_graph=True
        )
        assert all(h.heatmap[-1].weight.grad.abs().sum() > 0 for h in heads)
        model.zero_grad()
        sum(v for k, v in losses.items() if k.endswith('loss_bbox')).backward()
        # the box regression of the task whose class the referents have (cars) still learns
        grads = [h.reg[-1].weight.grad for h in heads]
        assert any(g is not None and g.abs().sum() > 0 for g in grads)
    finally:
        prior.loss_weight, prior.base_loss_weight, prior.detach_head = own, 0.0, False
        with torch.no_grad():
            prior.w_place.weight.zero_()


@pytest.mark.usefixtures('mmdet3d_scope')
def test_a_head_without_heatmaps_is_a_clear_error():
    cfg = load_config(REPO / TEXT_CONFIGS['pointpillars'])
    crop_point_cloud_range(cfg.model, (0.0, -5.12, 10.24, 5.12), fast_test=True)
    cfg.model.heatmap_prior = dict(type='PromptHeatmapPrior', point_cloud_range=PCR)
    with pytest.raises(TypeError, match='CenterPoint-style head'):
        MODELS.build(cfg.model)


@pytest.mark.usefixtures('mmdet3d_scope')
def test_a_detector_hands_its_heatmap_to_a_prior_that_reads_candidates():
    cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
    pcr = crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
    cfg.model.heatmap_prior = dict(
        type='PromptHeatmapPrior',
        point_cloud_range=pcr,
        suppress='below-best',
        loss_weight=0.0,
        candidate_score=0.05,
    )
    model = MODELS.build(cfg.model)
    model.init_weights()
    model.eval()
    seen = []
    model.heatmap_prior.register_forward_hook(lambda m, a, out: seen.append(a))
    points, sample = _frames(cfg, pcr, ['the car on the left'])[0]
    data = model.data_preprocessor(_batch([(points, sample)]), False)
    with torch.no_grad():
        model.predict(data['inputs'], data['data_samples'])
    x, _, _, _, heatmap = seen[0]
    assert heatmap is not None and heatmap.shape == (1, 3) + x.shape[2:]


def _motion_objects(velocities, height=16, width=16):
    """One radar cloud: four single-scan returns at each of three BEV cells far apart, the
    i-th with compensated radial velocity ``velocities[i]`` (m/s); their ``(row, col)``."""
    rows, cells = [], []
    for i, v in enumerate(velocities):
        x, y = 8.0 + 16.0 * i, 0.0  # columns 2, 7, 12 of 16 over 51.2 m; row 8
        cells.append((int((y + 25.6) / 51.2 * height), int(x / 51.2 * width)))
        for j in range(4):
            rows.append([x + 0.3 * j, y + 0.2 * j, 0.0, 1.0, 0.0, v, 0.0])
    return torch.tensor(rows), cells


def test_the_motion_encoder_s_features_are_read_beside_the_channels():
    """``motion_encoder=dict(hidden, features)``: the motion term reads the encoder's features
    after the channels, the words' own rows and the prompt's coefficients both; empty cells get
    nothing from either; every parameter gets a gradient once the coefficients are not 0."""
    torch.manual_seed(0)
    kw = dict(word_buckets=64, motion_map=dict(kernel=3, extremes=True, extremes_kernel=7))
    prior = build(motion_encoder=dict(hidden=8, features=5), **kw)
    plain = build(**kw)
    assert prior.num_motion == plain.num_motion == 11 and prior.num_motion_read == 16
    assert prior.w_motion.out_features == 3 * 16
    assert prior.word_coefficients.embedding_dim == plain.word_coefficients.embedding_dim + 3 * 5
    cloud, cells = _motion_objects([0.0, 1.0, 4.0])
    x = torch.randn(2, 8, 16, 16)
    text = random_text_features(2)
    prompts = ['cars crossing the road', 'cars that are stationary']
    prior.train()
    assert not prior(x, text, prompts, [cloud, cloud]).any()  # coefficients start at 0
    for name, param in prior.named_parameters():
        if 'weight' in name and not param.any():  # the zero-initialised maps, as after a step
            nn.init.normal_(param, std=0.1)
    bias = prior(x, text, prompts, [cloud, cloud])
    bias.square().mean().backward()
    missing = [n for n, p in prior.named_parameters() if p.grad is None or not p.grad.any()]
    assert not missing, missing
    # the motion term alone: nothing where no radar point is within the windows
    only_motion = build(motion_encoder=dict(hidden=8, features=5), **kw).eval()
    nn.init.normal_(only_motion.w_motion.weight, std=0.1)
    with torch.no_grad():
        out = only_motion(x, text, prompts, [cloud, cloud])
    assert out[:, :, 0, 0].abs().max() == 0 and out[:, :, 8, 7].abs().min() > 0
    with pytest.raises(ValueError, match='motion_encoder needs motion_map'):
        build(motion_encoder=dict(hidden=8))
    with pytest.raises(ValueError, match='positive hidden and features'):
        build(motion_encoder=dict(hidden=8, layers=2), **kw)


@pytest.mark.parametrize('encoder', [False, True])
def test_only_the_motion_encoder_can_rank_a_middle_doppler_over_both_ends(encoder):
    """Standing (0 m/s), "crossing" (1 m/s radial) and approaching-like (4 m/s) returns of
    one point count: every channel of the motion map is then affine in the velocity, so no
    coefficients of the channels alone rank the middle object over both others, whatever they
    are trained to; the encoder's features can."""
    torch.manual_seed(0)
    kw = dict(n=1, suppress=None, motion_map=dict(kernel=3, extremes=True, extremes_kernel=7))
    if encoder:
        kw['motion_encoder'] = dict(hidden=16, features=8)
    prior = build(**kw).train()
    cloud, cells = _motion_objects([0.0, 1.0, 4.0])
    x = torch.zeros(1, 8, 16, 16)
    text = random_text_features(1)
    params = list(prior.w_motion.parameters())
    if encoder:
        params += list(prior.motion_encoder.parameters())
    opt = torch.optim.Adam(params, lr=0.05)
    for _ in range(300):
        out = prior(x, text, None, [cloud])[0, 0]
        scores = torch.stack([out[r, c] for r, c in cells])
        loss = nn.functional.softplus(scores[[0, 2]] - scores[1]).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    prior.eval()
    with torch.no_grad():
        out = prior(x, text, None, [cloud])[0, 0]
    standing, crossing, radial = (float(out[r, c]) for r, c in cells)
    assert (crossing > max(standing, radial) + 1.0) == encoder
