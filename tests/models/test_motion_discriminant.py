"""The closed-form motion read-out of the prompt heatmap prior (``motion_discriminant=``):
per-word running statistics of the motion channels at the training prompts' referents and
distractors, their Fisher discriminant, and its wiring into ``TextConditioned3DDetector``."""

import numpy as np
import pytest
import torch
from mmdet3d.registry import MODELS
from mmdet3d.structures import LiDARInstance3DBoxes
from mmengine.structures import InstanceData

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.datasets.distractors import distractor_label, split_distractors
from t2r_plugin.models.layers.radar_motion import radar_motion_map
from t2r_plugin.models.text_fusion.heatmap_prior import hashed_word_ids
from t2r_plugin.models.text_fusion.motion_discriminant import WordMotionDiscriminant
from t2r_plugin.testing import (
    crop_point_cloud_range,
    load_config,
    model_point_features,
    synthetic_frame,
)
from tests import REPO
from tests.models._text_detectors import TEXT_CONFIGS


def _observe_two_words(disc, rng, batches=40):
    """Word 3: referents high on channel 0, distractors low; word 5: both alike."""
    for _ in range(batches):
        ref3 = torch.from_numpy(rng.normal(0, 1, (2, 3))) + torch.tensor([2.0, 0, 0])
        dis3 = torch.from_numpy(rng.normal(0, 1, (3, 3))) - torch.tensor([2.0, 0, 0])
        ref5 = torch.from_numpy(rng.normal(0, 1, (2, 3)))
        dis5 = torch.from_numpy(rng.normal(0, 1, (3, 3)))
        disc.observe([[3, 3, 9], [5, 9]], [ref3, ref5], [dis3, dis5])


def test_a_word_s_direction_separates_its_referents_from_its_distractors():
    disc = WordMotionDiscriminant(16, 3, shrinkage=5.0, ridge=0.1)
    assert not disc.directions([[3]])[0].any()  # nothing observed yet
    rng = np.random.default_rng(0)
    _observe_two_words(disc, rng)
    # a word counted once per sample; word 9 is in both samples
    assert disc.referent_count[3] == 80 and disc.distractor_count[3] == 120
    assert disc.referent_count[9] == 160 and disc.cell_count == 400
    (d3, d5, unseen), offsets = disc.directions([[3], [5], [7]])
    assert d3[0] > 0.5 and d3[0] > 5 * d3[1:].abs().max()
    assert d5.norm() < 0.2 * d3.norm()  # referents and distractors alike: about nothing
    assert not unseen.any()
    # written out: Fisher's discriminant in standardised channels, shrunk by the pair count
    n = disc.cell_count.item()
    mean = (disc.cell_sum / n).numpy()
    cov = disc.cell_outer.numpy() / n - np.outer(mean, mean)
    std = np.sqrt(np.diag(cov))
    corr = cov / np.outer(std, std)
    pos, neg = disc.referent_count[3].item(), disc.distractor_count[3].item()
    ref = (disc.referent_sum[3].numpy() / pos - mean) / std
    dis = (disc.distractor_sum[3].numpy() / neg - mean) / std
    pairs = pos * neg / (pos + neg)
    want = np.linalg.solve(corr + 0.1 * np.eye(3), pairs / (pairs + 5.0) * (ref - dis))
    np.testing.assert_allclose(d3.numpy(), want, rtol=1e-8)
    # through the midpoint of the two means: log-odds 0 there
    np.testing.assert_allclose(offsets[0].item(), -want @ (ref + dis) / 2, rtol=1e-8)
    assert not offsets[2]
    # a prompt's log-odds are the sum of its words'
    both, offset = disc.directions([[3, 5]])
    torch.testing.assert_close(both[0], d3 + d5)
    torch.testing.assert_close(offset[0], offsets[0] + offsets[1])
    # the score: log σ of the log-odds, at most 0; cells without points 0
    motion = torch.zeros(1, 3, 2, 2)
    motion[0, :, 0, 0] = torch.tensor([2.0, 0.0, 0.0])  # like word 3's referents
    motion[0, :, 1, 1] = torch.tensor([-2.0, 0.0, 0.0])  # like its distractors
    motion[0, :, 1, 0] = torch.tensor([40.0, 0.0, 0.0])  # far beyond the referents
    score = disc.score(motion, [[3]])
    z = (motion[0, :, 0, 0].double() - torch.from_numpy(mean)) / torch.from_numpy(std)
    want_score = torch.nn.functional.logsigmoid(d3 @ z + offsets[0]).float()
    torch.testing.assert_close(score[0, 0, 0], want_score)
    assert -0.5 < score[0, 0, 0] < 0 and score[0, 1, 1] < -1.5
    assert score[0, 0, 0] < score[0, 1, 0] <= 0  # bounded: no better than a sure fit
    assert score[0, 0, 1] == 0
    # the statistics are buffers: a checkpoint carries them
    again = WordMotionDiscriminant(16, 3, shrinkage=5.0, ridge=0.1)
    again.load_state_dict(disc.state_dict())
    for a, b in zip(again.directions([[3, 5]]), disc.directions([[3, 5]]), strict=True):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize(
    'kw', [dict(num_words=0), dict(num_channels=0), dict(shrinkage=-1.0), dict(ridge=-0.1)]
)
def test_bad_discriminant_options_are_clear_errors(kw):
    args = {**dict(num_words=4, num_channels=3), **kw}
    with pytest.raises(ValueError, match='WordMotionDiscriminant'):
        WordMotionDiscriminant(**args)


PRIOR = dict(
    type='PromptHeatmapPrior',
    word_buckets=256,
    loss_weight=0.0,
    suppress='below-best',
    motion_map=dict(velocity_column=5, time_column=6, velocity_scale=1.0),
    motion_discriminant=dict(shrinkage=1.0),
)


def _model(pcr, cfg, **prior):
    cfg.model.referent_loss = dict(loss_weight=1.0)
    cfg.model.heatmap_prior = dict(PRIOR, point_cloud_range=pcr, **prior)
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    return model


def _frame(cfg, pcr, prompt):
    """A referent car in the centre of the crop; distractors: a car and a pedestrian."""
    points, sample = synthetic_frame(
        pcr, model_point_features(cfg.model), prompt=prompt, seed=0, label=2, box_dim=7
    )
    points[:, 5] = torch.where(points[:, 0] > 8.0, -4.0, 0.5)  # Doppler: a fast part, m/s
    points[:, 6] = -(torch.arange(len(points)) % 5).float()  # scans 0 .. -4
    gt = sample.gt_instances_3d
    boxes = [[4.0, 3.5, -1.6, 4.0, 1.8, 1.6, 0.0], [9.0, -4.0, -1.6, 0.8, 0.6, 1.7, 0.0]]
    merged = InstanceData()
    merged.bboxes_3d = LiDARInstance3DBoxes.cat(
        [gt.bboxes_3d, LiDARInstance3DBoxes(torch.tensor(boxes), box_dim=7)]
    )
    merged.labels_3d = torch.cat([gt.labels_3d, distractor_label(torch.tensor([2, 0]))])
    sample.gt_instances_3d = merged
    return points, sample


@pytest.mark.usefixtures('mmdet3d_scope')
def test_the_detector_adds_its_objects_to_the_statistics_and_the_prior_reads_them():
    """A training step adds the motion channels at the sample's referent's and distractors'
    centre cells under the prompt's words; the prior's scale then gets a gradient, and in eval
    the stored statistics move the answer."""
    cfg = load_config(REPO / TEXT_CONFIGS['centerpoint_pillar'])
    pcr = crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
    with pytest.raises(ValueError, match='motion_discriminant needs motion_map and word_buckets'):
        _model(pcr, cfg, word_buckets=0)
    model = _model(pcr, cfg)
    prior = model.heatmap_prior
    assert 'w_discriminant' in dict(prior.named_children())
    # a coefficient layer: its weights zero at init, its constant scale_init (1)
    assert not prior.w_discriminant.weight.any()
    assert prior.w_discriminant.bias.shape == (3,) and (prior.w_discriminant.bias == 1.0).all()
    assert not prior.motion_discriminant.directions([[1, 2]])[0].any()  # score 0 at first
    prompt = 'the car approaching us'
    points, sample = _frame(cfg, pcr, prompt)
    model.train()
    data = model.data_preprocessor(dict(inputs=dict(points=[points]), data_samples=[sample]), True)
    referents, distractors = split_distractors(data['data_samples'][0].gt_instances_3d)
    model.loss(data['inputs'], data['data_samples'])
    disc = prior.motion_discriminant
    ids = sorted(set(hashed_word_ids(prompt, 256)))
    assert disc.referent_count[ids].tolist() == [1.0] * len(ids)
    assert disc.distractor_count[ids].tolist() == [2.0] * len(ids)
    assert disc.cell_count == 3 and disc.referent_count.sum() == len(ids)
    # the channels at the three centre cells, from the points on the head's grid
    head = model.pts_bbox_head
    tc = head.train_cfg
    cell = tc['voxel_size'][0] * tc['out_size_factor']
    size = round((pcr[3] - pcr[0]) / cell)
    motion = radar_motion_map(
        [data['inputs']['points'][0]], pcr, size, size, **PRIOR['motion_map']
    )[0]
    row, col, _ = model._object_cells(referents, tc, size, size, motion.device)
    torch.testing.assert_close(disc.referent_sum[ids[0]].float(), motion[:, row, col].sum(1))
    row, col, _ = model._object_cells(distractors, tc, size, size, motion.device)
    torch.testing.assert_close(disc.distractor_sum[ids[0]].float(), motion[:, row, col].sum(1))
    assert prior.last_motion_observation is None  # taken by the detector, no map kept

    # with statistics the score reaches the loss (a second step: statistics of two)
    model.zero_grad()
    losses = model.loss(data['inputs'], data['data_samples'])
    sum(v for k, v in losses.items() if 'loss' in k).backward()
    assert prior.w_discriminant.bias.grad.abs().sum() > 0
    assert disc.cell_count == 6

    model.eval()
    outs = []
    hook = prior.register_forward_hook(lambda m, a, out: outs.append(out))
    try:
        with torch.no_grad():
            model.predict(data['inputs'], data['data_samples'])
            stored = {k: v.clone() for k, v in disc.state_dict().items()}
            for v in disc.buffers():
                v.zero_()
            model.predict(data['inputs'], data['data_samples'])
            disc.load_state_dict(stored)
    finally:
        hook.remove()
    assert disc.cell_count == 6  # eval adds nothing
    assert not torch.allclose(outs[0], outs[1], atol=1e-4)  # the statistics move the answer
