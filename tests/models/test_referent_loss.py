"""The referent loss of ``TextConditioned3DDetector`` (``referent_loss=``): distractors leave
the head's ground truth, and the loss scores the final heatmap logits at the very cells the
head's own targets put the referents' and the distractors' peaks in."""

import math

import pytest
import torch
from mmdet3d.registry import MODELS
from mmdet3d.structures import LiDARInstance3DBoxes
from mmengine.structures import InstanceData

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.datasets.distractors import distractor_label, split_distractors
from t2r_plugin.testing import (
    crop_point_cloud_range,
    load_config,
    model_point_features,
    synthetic_frame,
)
from tests import REPO
from tests.models._text_detectors import TEXT_CONFIGS

_BUILT = {}


def detector(**options):
    """The cropped text-conditioned CenterPoint-pillar config with the referent loss."""
    key = tuple(sorted(options.items()))
    if key not in _BUILT:
        cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
        pcr = crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
        cfg.model.referent_loss = dict(loss_weight=1.0)
        cfg.model.update(options)
        torch.manual_seed(0)
        model = MODELS.build(cfg.model)
        model.init_weights()
        _BUILT[key] = (model, cfg, pcr)
    return _BUILT[key]


def _with_distractors(sample, boxes, classes):
    """The sample with further objects of ``classes`` appended as distractors."""
    out = sample.clone()
    gt = out.gt_instances_3d
    extra = LiDARInstance3DBoxes(torch.tensor(boxes, dtype=torch.float32), box_dim=7)
    merged = InstanceData()
    merged.bboxes_3d = LiDARInstance3DBoxes.cat([gt.bboxes_3d, extra])
    merged.labels_3d = torch.cat([gt.labels_3d, distractor_label(torch.tensor(classes))])
    out.gt_instances_3d = merged
    return out


def _frames(cfg, pcr, prompts):
    # one referent car in the centre of the crop; distractors: a car on the left, a pedestrian
    # on the right
    items = []
    for i, prompt in enumerate(prompts):
        points, sample = synthetic_frame(
            pcr, model_point_features(cfg.model), prompt=prompt, seed=i, label=2, box_dim=7
        )
        boxes = [[4.0, 3.5, -1.6, 4.0, 1.8, 1.6, 0.0], [9.0, -4.0, -1.6, 0.8, 0.6, 1.7, 0.0]]
        items.append((points, _with_distractors(sample, boxes, [2, 0])))
    return items


def _batch(items):
    return dict(inputs=dict(points=[p for p, _ in items]), data_samples=[s for _, s in items])


def test_split_distractors_restores_their_classes():
    gt = InstanceData()
    gt.labels_3d = torch.tensor([2, distractor_label(0), 1, distractor_label(2)])
    gt.scores = torch.arange(4.0)
    referents, distractors = split_distractors(gt)
    assert referents.labels_3d.tolist() == [2, 1] and referents.scores.tolist() == [0.0, 2.0]
    assert distractors.labels_3d.tolist() == [0, 2] and distractors.scores.tolist() == [1.0, 3.0]
    plain = InstanceData(labels_3d=torch.tensor([0, 1]))
    same, none = split_distractors(plain)
    assert same is plain and len(none) == 0


@pytest.mark.usefixtures('mmdet3d_scope')
def test_distractors_leave_the_heads_ground_truth():
    model, cfg, pcr = detector()
    model.train()
    items = _frames(cfg, pcr, ['the car ahead', 'the cars in front of us'])
    plain = [(p, s.clone()) for p, s in items]
    for _, s in plain:
        s.gt_instances_3d = split_distractors(s.gt_instances_3d)[0]
    torch.manual_seed(0)
    data = model.data_preprocessor(_batch(items), True)
    with_distractors = model.loss(data['inputs'], data['data_samples'])
    # the caller's samples keep their ground truth (a second loss call sees the same batch)
    assert [len(s.gt_instances_3d) for s in data['data_samples']] == [3, 3]
    torch.manual_seed(0)
    data = model.data_preprocessor(_batch(plain), True)
    without = model.loss(data['inputs'], data['data_samples'])
    head_keys = [k for k in without if k.startswith('task')]
    assert head_keys
    for key in head_keys:  # the head saw the referents only, both times
        assert torch.equal(with_distractors[key], without[key]), key
    # the referent loss sees the distractors: only the first batch has any
    assert float(with_distractors['loss_referents']) != float(without['loss_referents'])


def _one_frame():
    """The model in training mode, its head, and one preprocessed frame with distractors."""
    model, cfg, pcr = detector()
    model.train()
    data = model.data_preprocessor(_batch(_frames(cfg, pcr, ['the car ahead'])), True)
    return model, model.pts_bbox_head, data


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_loss_scores_the_cells_of_the_heads_own_targets():
    model, head, data = _one_frame()
    seen = []
    hook = head.register_forward_hook(
        lambda m, a, out: seen.append(torch.cat([t[0]['heatmap'] for t in out], dim=1))
    )
    try:
        gt = data['data_samples'][0].gt_instances_3d
        losses = model.loss(data['inputs'], data['data_samples'])
    finally:
        hook.remove()
    heatmap = seen[0][0]  # (3, H, W) logits
    referents, distractors = split_distractors(gt)
    assert len(referents) == 1 and len(distractors) == 2

    def peaks(instances):
        # the head's own targets: the cell where an object's Gaussian is 1, in its class channel
        target = torch.cat(head.get_targets([head._with_zero_velocity(instances)])[0], 1)[0]
        return [tuple(c.tolist()) for c in (target == 1).nonzero()]

    cells = [(1.0, c) for c in peaks(referents)] + [(0.0, c) for c in peaks(distractors)]
    assert len(cells) == 3
    logits = torch.stack([heatmap[c] for _, c in cells])
    want = torch.nn.functional.binary_cross_entropy_with_logits(
        logits, torch.tensor([t for t, _ in cells])
    )
    assert torch.allclose(losses['loss_referents'], want, atol=1e-6)
    losses['loss_referents'].backward()
    grads = [p.grad for p in model.pts_bbox_head.parameters() if p.grad is not None]
    assert grads and any(g.abs().sum() > 0 for g in grads)
    model.zero_grad(set_to_none=True)


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_loss_lowers_the_distractors_scores_and_raises_the_referents():
    model, head, data = _one_frame()
    gt = data['data_samples'][0].gt_instances_3d.clone()
    state = {k: v.clone() for k, v in model.state_dict().items()}
    # the heatmap branches alone: the features under them stay, so what moves is the logit
    # at the scored cells (the backbone's batch norm would move every cell at batch 1)
    heatmap_params = [p for t in head.task_heads for p in t.heatmap.parameters()]
    optim = torch.optim.SGD(heatmap_params, lr=0.05)
    seen = []
    hook = head.register_forward_hook(
        lambda m, a, out: seen.append(torch.cat([t[0]['heatmap'] for t in out], dim=1).detach())
    )
    try:
        for _ in range(4):
            for sample in data['data_samples']:
                sample.gt_instances_3d = gt.clone()
            loss = model.loss(data['inputs'], data['data_samples'])['loss_referents']
            optim.zero_grad()
            loss.backward()
            optim.step()
    finally:
        hook.remove()
        model.load_state_dict(state)
    referents, distractors = split_distractors(gt)

    def score(heatmap, instances):
        target = torch.cat(head.get_targets([head._with_zero_velocity(instances)])[0], 1)[0]
        return heatmap[0][target == 1]

    first, last = seen[0], seen[-1]
    assert (score(last, distractors) < score(first, distractors)).all()
    assert (score(last, referents) > score(first, referents)).all()


@pytest.mark.usefixtures('mmdet3d_scope')
@pytest.mark.parametrize(
    'option, error, match',
    [
        (dict(loss_weight=-1.0), ValueError, 'loss_weight must be >= 0'),
        (dict(loss_weight=1.0, margin=2), ValueError, 'takes only loss_weight'),
    ],
)
def test_bad_options_are_clear_errors(option, error, match):
    cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
    crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
    cfg.model.referent_loss = option
    with pytest.raises(error, match=match):
        MODELS.build(cfg.model)


@pytest.mark.usefixtures('mmdet3d_scope')
def test_a_head_without_heatmaps_is_a_clear_error():
    cfg = load_config(REPO / TEXT_CONFIGS['pointpillars'])
    crop_point_cloud_range(cfg.model, (0.0, -5.12, 10.24, 5.12), fast_test=True)
    cfg.model.referent_loss = dict(loss_weight=1.0)
    with pytest.raises(TypeError, match='referent_loss needs a CenterPoint-style head'):
        MODELS.build(cfg.model)


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_prior_s_gate_is_trained_at_the_referents_and_distractors():
    """``suppress='gate'`` with ``gate_loss_weight``: the binary cross-entropy of the gate
    ``σ(z)`` (the prior's output is ``log σ(z)``) at the cells of the head's own targets, 1 at
    the referent and 0 at the distractors; it trains the prior, and the losses of the sum do
    not."""
    cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
    pcr = crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
    cfg.model.referent_loss = dict(loss_weight=1.0)
    cfg.model.heatmap_prior = dict(
        type='PromptHeatmapPrior',
        point_cloud_range=pcr,
        suppress='gate',
        loss_weight=0.0,
        gate_loss_weight=2.0,
    )
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    model.train()
    with torch.no_grad():  # a gate that differs between cells
        torch.nn.init.normal_(model.heatmap_prior.w_content.weight, std=0.5)
    data = model.data_preprocessor(_batch(_frames(cfg, pcr, ['the car ahead'])), True)
    head, outs = model.pts_bbox_head, []
    hook = model.heatmap_prior.register_forward_hook(lambda m, a, out: outs.append(out))
    try:
        gt = data['data_samples'][0].gt_instances_3d
        losses = model.loss(data['inputs'], data['data_samples'])
    finally:
        hook.remove()
    log_gate = outs[0][0]  # (3, H, W)
    assert (log_gate < 0).all()
    referents, distractors = split_distractors(gt)
    target = torch.cat(head.get_targets([head._with_zero_velocity(referents)])[0], 1)[0]
    others = torch.cat(head.get_targets([head._with_zero_velocity(distractors)])[0], 1)[0]
    cells = [(1.0, tuple(c.tolist())) for c in (target == 1).nonzero()]
    cells += [(0.0, tuple(c.tolist())) for c in (others == 1).nonzero()]
    assert len(cells) == 3
    gate = torch.stack([log_gate[c] for _, c in cells]).exp()
    want = torch.nn.functional.binary_cross_entropy(gate, torch.tensor([t for t, _ in cells]))
    assert torch.allclose(losses['loss_prior_gate'], 2.0 * want, atol=1e-5)
    model.zero_grad()
    sum(v for k, v in losses.items() if k != 'loss_prior_gate').backward(retain_graph=True)
    assert all(p.grad is None or not p.grad.any() for p in model.heatmap_prior.parameters())
    assert model.pts_bbox_head.task_heads[0].heatmap[-1].weight.grad.abs().sum() > 0
    losses['loss_prior_gate'].backward()
    assert model.heatmap_prior.w_bias.weight.grad.abs().sum() > 0
    assert model.heatmap_prior.w_content.weight.grad.abs().sum() > 0
    # with gate_negative_score the head's unexplained answers are scored 0 as well
    model.heatmap_prior.gate_negative_score = 0.05  # the head starts at ~0.1 everywhere
    bases, outs = [], []
    keep = head.register_forward_hook(
        lambda m, a, out: bases.append(torch.cat([t[0]['heatmap'] for t in out], 1))
    )
    hook = model.heatmap_prior.register_forward_hook(lambda m, a, out: outs.append(out))
    try:
        torch.manual_seed(0)
        more = model.loss(data['inputs'], data['data_samples'])
    finally:
        keep.remove(), hook.remove()
        model.heatmap_prior.gate_negative_score = None
    logit = lambda g: torch.log(g) - torch.log1p(-g)  # noqa: E731
    gate_logits = logit(outs[0].exp())
    # the head's heatmap before the prior: the hooked output minus the prior's
    hard = model._gate_hard_negatives(
        gate_logits, bases[0] - outs[0], torch.cat([target.unsqueeze(0)], 0), 0.05, 8
    )
    assert 0 < len(hard) <= 8
    at_objects = torch.stack([gate_logits[0][c] for _, c in cells])
    want = torch.nn.functional.binary_cross_entropy_with_logits(
        torch.cat([at_objects, hard]),
        torch.tensor([t for t, _ in cells] + [0.0] * len(hard)),
    )
    assert torch.allclose(more['loss_prior_gate'], 2.0 * want, atol=1e-4)


def test_the_gate_s_hard_negatives_are_the_head_s_answers_no_referent_explains():
    """``gate_negative_score``: local maxima of the head's probability of at least that,
    outside every referent's target Gaussian, the strongest first."""
    from t2r_plugin.models.detectors.text_conditioned import TextConditionedMixin

    base = torch.full((1, 2, 8, 8), -6.0)
    base[0, 0, 2, 2] = 2.0  # a referent's peak: inside its Gaussian, not a negative
    base[0, 0, 6, 6] = 0.0  # the head's answer no referent explains (p 0.5)
    base[0, 1, 1, 6] = 1.0  # another class's answer (p 0.73)
    base[0, 1, 1, 5] = 0.5  # beside it, not a local maximum
    base[0, 1, 5, 1] = -3.0  # below the score (p 0.05)
    targets = torch.zeros_like(base)
    targets[0, 0, 1:4, 1:4] = 0.5
    targets[0, 0, 2, 2] = 1.0
    gate = torch.arange(128.0).view(1, 2, 8, 8)
    hard = TextConditionedMixin._gate_hard_negatives(gate, base, targets, 0.1, 8)
    assert hard.tolist() == [gate[0, 1, 1, 6].item(), gate[0, 0, 6, 6].item()]
    one = TextConditionedMixin._gate_hard_negatives(gate, base, targets, 0.1, 1)
    assert one.tolist() == [gate[0, 1, 1, 6].item()]


def test_the_gate_s_answer_loss_weights_every_cell_by_the_head_s_probability():
    """``gate_answer_weight``: the cross-entropy of the gate against the referents' heatmaps
    at every cell, weighted by the head's probability before the prior: a cell the head does
    not answer hardly counts, an answer no referent explains counts as a negative."""
    from t2r_plugin.models.detectors.text_conditioned import TextConditionedMixin

    base = torch.full((1, 1, 4, 4), -20.0)  # the head answers two cells only
    base[0, 0, 1, 1] = 0.0  # p 0.5, a referent's centre (target 1)
    base[0, 0, 3, 3] = 0.0  # p 0.5, no referent there (target 0)
    targets = torch.zeros_like(base)
    targets[0, 0, 1, 1] = 1.0
    gate = torch.zeros_like(base, requires_grad=True)  # σ = 0.5 everywhere
    with torch.no_grad():
        gate[0, 0, 0, 0] = -50.0  # a wrong gate where the head does not answer: ~no weight
    loss = TextConditionedMixin._gate_answer_loss(gate, base, targets)
    assert torch.allclose(loss, torch.tensor(math.log(2.0)), atol=1e-4)
    loss.backward()
    # the gradient lowers the gate at the unexplained answer and raises it at the referent
    assert gate.grad[0, 0, 1, 1] < 0 < gate.grad[0, 0, 3, 3]
    assert gate.grad[0, 0, 0, 0].abs() < 1e-6


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_gate_s_answer_loss_is_wired_into_the_detector():
    """With ``gate_answer_weight`` the detector's losses hold ``loss_prior_gate_answers``: the
    weighted cross-entropy of the gate's logits against the head's own target heatmaps, and it
    trains the prior; the option needs ``suppress='gate'``."""
    cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
    pcr = crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
    cfg.model.referent_loss = dict(loss_weight=1.0)
    prior = dict(type='PromptHeatmapPrior', point_cloud_range=pcr, loss_weight=0.0)
    with pytest.raises(ValueError, match="gate_answer_weight are losses of suppress='gate'"):
        MODELS.build(dict(cfg.model, heatmap_prior=dict(prior, gate_answer_weight=1.0)))
    cfg.model.heatmap_prior = dict(
        prior, suppress='gate', gate_loss_weight=1.0, gate_answer_weight=0.5
    )
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    model.train()
    data = model.data_preprocessor(_batch(_frames(cfg, pcr, ['the car ahead'])), True)
    head, bases, outs = model.pts_bbox_head, [], []
    keep = head.register_forward_hook(
        lambda m, a, out: bases.append(torch.cat([t[0]['heatmap'] for t in out], 1))
    )
    hook = model.heatmap_prior.register_forward_hook(lambda m, a, out: outs.append(out))
    try:
        gt = split_distractors(data['data_samples'][0].gt_instances_3d)[0]
        losses = model.loss(data['inputs'], data['data_samples'])
    finally:
        keep.remove(), hook.remove()
    logit = lambda g: torch.log(g) - torch.log1p(-g)  # noqa: E731
    target = torch.cat(head.get_targets([head._with_zero_velocity(gt)])[0], 1)
    want = _answer_loss_written_out(logit(outs[0].exp()), bases[0] - outs[0], target)
    assert torch.allclose(losses['loss_prior_gate_answers'], 0.5 * want, atol=1e-4)
    model.zero_grad()
    losses['loss_prior_gate_answers'].backward()
    assert model.heatmap_prior.w_bias.weight.grad.abs().sum() > 0


def _answer_loss_written_out(gate, base, targets):
    """The answer loss written out: Σ σ(base) BCE(σ(gate), targets) / Σ σ(base)."""
    w = base.sigmoid()
    p = gate.sigmoid().clamp(1e-7, 1 - 1e-7)
    bce = -(targets * p.log() + (1 - targets) * (1 - p).log())
    return (w * bce).sum() / w.sum()


def _instances(boxes, labels):
    gt = InstanceData()
    gt.bboxes_3d = LiDARInstance3DBoxes(torch.tensor(boxes, dtype=torch.float32), box_dim=7)
    gt.labels_3d = torch.tensor(labels)
    return gt


def test_the_rank_loss_scores_every_referent_distractor_pair_of_a_sample():
    """``rank_loss_weight``: per sample the mean of ``softplus(m_d - m_r)`` over its (referent,
    distractor) pairs at their centre cells and class channels; a sample without distractors
    gives no pair; the gradient raises the referent and lowers the distractor."""
    from t2r_plugin.models.detectors.text_conditioned import TextConditionedMixin

    train_cfg = dict(
        point_cloud_range=[0.0, 0.0, -3.0, 8.0, 8.0, 1.0], voxel_size=[0.5, 0.5], out_size_factor=2
    )  # 1 m cells, 8 x 8
    maps = torch.zeros(2, 2, 8, 8, requires_grad=True)
    with torch.no_grad():
        maps[0, 0, 2, 1] = 1.0  # referent (class 0) at x 1.5, y 2.5
        maps[0, 1, 5, 6] = 3.0  # distractor (class 1) at x 6.5, y 5.5
        maps[0, 0, 5, 6] = -9.0  # the distractor's cell in another class: not read
    referents = [
        _instances([[1.5, 2.5, 0, 1, 1, 1, 0]], [0]),
        _instances([[3.5, 3.5, 0, 1, 1, 1, 0]], [1]),
    ]
    distractors = [
        _instances([[6.5, 5.5, 0, 1, 1, 1, 0], [20.0, 1.0, 0, 1, 1, 1, 0]], [1, 0]),
        referents[1][:0],
    ]  # the second one outside the grid; sample 1: none
    loss = TextConditionedMixin._rank_loss(maps, referents, distractors, train_cfg)
    assert torch.allclose(loss, torch.nn.functional.softplus(torch.tensor(2.0)), atol=1e-6)
    loss.backward()
    assert maps.grad[0, 0, 2, 1] < 0 < maps.grad[0, 1, 5, 6]
    assert maps.grad[1].abs().sum() == 0 and maps.grad[0, 0, 5, 6] == 0
    none = TextConditionedMixin._rank_loss(
        maps, referents[1:] * 2, [referents[1][:0]] * 2, train_cfg
    )
    assert none.item() == 0.0 and none.requires_grad


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_rank_loss_is_wired_into_the_detector():
    """With ``rank_loss_weight`` the detector's losses hold ``loss_prior_rank`` of the prior's
    output at the sample's referent and distractors, and it trains the prior; the option is
    refused with ``suppress='gate'``."""
    cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
    pcr = crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
    cfg.model.referent_loss = dict(loss_weight=1.0)
    prior = dict(type='PromptHeatmapPrior', point_cloud_range=pcr, loss_weight=0.0)
    with pytest.raises(ValueError, match="rank_loss_weight ranks the prior's output"):
        MODELS.build(
            dict(
                cfg.model,
                heatmap_prior=dict(
                    prior, suppress='gate', gate_loss_weight=1.0, rank_loss_weight=1.0
                ),
            )
        )
    with pytest.raises(ValueError, match='rank_loss_weight must be >= 0'):
        MODELS.build(dict(cfg.model, heatmap_prior=dict(prior, rank_loss_weight=-1.0)))
    cfg.model.heatmap_prior = dict(prior, suppress='below-best', rank_loss_weight=0.5)
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    with torch.no_grad():  # a prior that already prefers some cells (zero at init: loss log 2)
        model.heatmap_prior.w_bias.bias.copy_(torch.tensor([0.0, 0.0, 1.0]))
        model.heatmap_prior.w_place.bias.normal_(0.0, 1.0)
    model.train()
    data = model.data_preprocessor(_batch(_frames(cfg, pcr, ['the car ahead'])), True)
    outs = []
    hook = model.heatmap_prior.register_forward_hook(lambda m, a, out: outs.append(out))
    try:
        gt, others = split_distractors(data['data_samples'][0].gt_instances_3d)
        losses = model.loss(data['inputs'], data['data_samples'])
    finally:
        hook.remove()
    head = model.pts_bbox_head
    values, targets = model._at_object_centres(outs[0], [gt], [others], head.train_cfg)
    assert int(targets.sum()) == 1 and len(targets) == 3  # one referent, two distractors
    want = torch.nn.functional.softplus(values[targets < 0.5] - values[targets > 0.5]).mean()
    assert torch.allclose(losses['loss_prior_rank'], 0.5 * want, atol=1e-5)
    assert abs(want.item() - math.log(2.0)) > 1e-3  # the prior's preference is scored
    model.zero_grad()
    losses['loss_prior_rank'].backward()
    assert model.heatmap_prior.w_place.weight.grad.abs().sum() > 0
