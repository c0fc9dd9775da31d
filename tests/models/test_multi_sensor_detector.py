"""The multi-sensor, text-conditioned detector: radar + LiDAR branches, sensor fusion, GGF.

Built with the registry from the demo T-RadarNet config (cropped for speed) with a LiDAR
branch added (``tests/models/_multi_sensor.py``); the data go through the real
``MultiSensorDataPreprocessor`` (per-sensor hard voxelization).
"""

import pytest
import torch
from mmdet3d.registry import MODELS
from mmengine.optim import OptimWrapper
from mmengine.registry import init_default_scope

import t2r_plugin  # noqa: F401  (registration, spconv CPU backward fix)
from t2r_plugin.models import MultiSensorMixin, TextConditionedMixin
from t2r_plugin.testing import assert_same_detections
from tests.models._multi_sensor import (
    batch,
    clone_batch,
    multi_sensor_frame,
    multi_sensor_model_cfg,
)

FUSIONS = {'routed': 'TextRoutedSensorFusion', 'concat': 'ConcatConvSensorFusion'}
_MODELS = {}


@pytest.fixture(autouse=True)
def _mmdet3d_scope():
    init_default_scope('mmdet3d')


def built(kind, **options):
    key = (kind, tuple(sorted(options.items())))
    if key not in _MODELS:
        cfg, pcr = multi_sensor_model_cfg(FUSIONS[kind], **options)
        torch.manual_seed(0)
        model = MODELS.build(cfg.model)
        model.init_weights()
        _MODELS[key] = (model, cfg, pcr)
    return _MODELS[key]


def predict(model, data):
    model.eval()
    with torch.no_grad():
        return model.test_step(clone_batch(data))


@pytest.mark.parametrize('kind', list(FUSIONS))
def test_trains_a_step_through_every_branch_and_predicts(kind):
    model, cfg, pcr = built(kind)
    assert isinstance(model, MultiSensorMixin) and isinstance(model, TextConditionedMixin)
    assert model.sensor_names == ['radar', 'lidar']
    model.train()
    frames = [multi_sensor_frame(pcr, i) for i in range(2)]
    data = batch(frames)
    optim = OptimWrapper(torch.optim.SGD(model.parameters(), lr=0.0))  # keep the shared model
    parsed = {}
    orig_update = optim.update_params

    def capture(loss, **kw):
        parsed['loss'] = loss
        loss.backward()
        grads = {n: p.grad for n, p in model.named_parameters() if p.requires_grad}
        parsed['grads'] = {n: g is not None and bool(g.abs().sum() > 0) for n, g in grads.items()}
        optim.zero_grad()

    optim.update_params = capture
    try:
        log = model.train_step(data, optim)
    finally:
        optim.update_params = orig_update
    assert torch.isfinite(log['loss'])
    assert float(log['used_radar']) == 1.0 and float(log['used_lidar']) == 1.0
    grads = parsed['grads']
    for prefix in (
        'pts_voxel_encoder.',
        'sensor_branches.lidar.voxel_encoder.',
        'sensor_fusion.',
        'text_fusion.',
        'pts_backbone.',
    ):
        mine = {n: g for n, g in grads.items() if n.startswith(prefix)}
        assert mine and any(mine.values()), prefix
    if kind == 'routed':  # the prompt routes the sensors: its MLP is trained
        assert all(g for n, g in grads.items() if n.startswith('sensor_fusion.text_logits'))
    # the data preprocessor copies the samples: the model's own samples record the sensors
    processed = model.data_preprocessor(clone_batch(data), True)
    with torch.no_grad():
        model(**processed, mode='loss')
    used = [s.metainfo['sensors_used'] for s in processed['data_samples']]
    assert used == [['radar', 'lidar']] * 2

    results = predict(model, batch(frames[:1]))
    pred = results[0].pred_instances_3d
    assert len(pred.scores_3d) > 0 and torch.isfinite(pred.bboxes_3d.tensor).all()
    assert results[0].metainfo['sensors_used'] == ['radar', 'lidar']


@pytest.mark.parametrize('kind', list(FUSIONS))
def test_a_missing_sensor_is_not_a_crash_and_is_reported(kind):
    model, cfg, pcr = built(kind)
    both = multi_sensor_frame(pcr, 0)
    no_lidar = multi_sensor_frame(pcr, 0, lidar=False)
    absent = predict(model, batch([no_lidar], with_lidar_key=False))[0]
    empty = predict(model, batch([no_lidar]))[0]
    assert absent.metainfo['sensors_used'] == empty.metainfo['sensors_used'] == ['radar']
    assert_same_detections(absent.pred_instances_3d, empty.pred_instances_3d)
    # LiDAR points all out of range are no LiDAR either
    far = list(both)
    far[1] = both[1].clone()
    far[1][:, 0] += 1000.0
    out_of_range = predict(model, batch([tuple(far)]))[0]
    assert out_of_range.metainfo['sensors_used'] == ['radar']
    assert_same_detections(out_of_range.pred_instances_3d, empty.pred_instances_3d)
    # with the LiDAR, the answer changes
    full = predict(model, batch([both]))[0]
    a, b = full.pred_instances_3d.scores_3d, empty.pred_instances_3d.scores_3d
    assert a.shape != b.shape or not torch.allclose(a, b)
    # LiDAR alone, and a batch mixing a radar-only and a LiDAR-only frame
    lidar_only = multi_sensor_frame(pcr, 1, radar=False)
    results = predict(model, batch([no_lidar, lidar_only]))
    assert [r.metainfo['sensors_used'] for r in results] == [['radar'], ['lidar']]
    assert all(torch.isfinite(r.pred_instances_3d.bboxes_3d.tensor).all() for r in results)
    # a batch without any point in range says so
    nothing = multi_sensor_frame(pcr, 0, lidar=False, radar=False)
    with pytest.raises(ValueError, match='no sensor has a point in range'):
        predict(model, batch([nothing]))


def test_sensor_dropout_keeps_at_least_one_sensor_and_drops_at_its_rate():
    model, cfg, pcr = built('routed', sensor_dropout=0.4)
    assert model.sensor_dropout == {'radar': 0.4, 'lidar': 0.4}
    valid = torch.ones(4000, 2, dtype=torch.bool)
    valid[:1000, 1] = False  # radar only: radar is never dropped there
    torch.manual_seed(0)
    kept = model.drop_sensors(valid)
    assert not (kept & ~valid).any()
    assert kept.any(1).all()
    assert kept[:1000, 0].all()
    rate = 1 - kept[1000:].float().mean(0)  # both present: P(drop) = 0.4 * (1 - 0.4 / 2)
    assert torch.allclose(rate, torch.tensor([0.32, 0.32]), atol=0.03)
    # in training the model reports what it used; at inference nothing is dropped
    model.train()
    frames = [multi_sensor_frame(pcr, i) for i in range(8)]
    processed = model.data_preprocessor(batch(frames), True)
    torch.manual_seed(3)
    with torch.no_grad():
        losses = model(**processed, mode='loss')
    used = [s.metainfo['sensors_used'] for s in processed['data_samples']]
    assert all(u for u in used) and any(len(u) == 1 for u in used)
    assert float(losses['used_lidar']) == sum('lidar' in u for u in used) / len(used)
    assert predict(model, batch(frames[:1]))[0].metainfo['sensors_used'] == ['radar', 'lidar']
    with pytest.raises(ValueError, match=r'sensor_dropout must be in \[0, 1\)'):
        model._dropout_probs(1.0)
    with pytest.raises(ValueError, match="unknown sensors \\['camera'\\]"):
        model._dropout_probs({'camera': 0.1})


@pytest.mark.parametrize('kind', list(FUSIONS))
def test_multi_prompt_inference_runs_the_branches_once(kind):
    model, cfg, pcr = built(kind)
    model.eval()
    data = batch([multi_sensor_frame(pcr, 0)])
    prompts = ['the car on the left moving away from us', 'any car', 'a pedestrian']
    calls = {'radar': [], 'lidar': [], 'backbone': []}
    hooks = [
        model.pts_middle_encoder.register_forward_hook(
            lambda m, a, o: calls['radar'].append(o.shape[0])
        ),
        model.sensor_branches['lidar']['middle_encoder'].register_forward_hook(
            lambda m, a, o: calls['lidar'].append(o.shape[0])
        ),
        model.pts_backbone.register_forward_hook(
            lambda m, a, o: calls['backbone'].append(a[0].shape[0])
        ),
    ]
    try:
        multi = model.predict_prompts(clone_batch(data), prompts)
    finally:
        for h in hooks:
            h.remove()
    # the text-routed fusion makes one map per prompt; the text-free one runs the backbone once
    assert calls == {
        'radar': [1],
        'lidar': [1],
        'backbone': [len(prompts) if kind == 'routed' else 1],
    }
    assert [r.metainfo['sensors_used'] for r in multi] == [['radar', 'lidar']] * len(prompts)
    for prompt, got in zip(prompts, multi, strict=True):
        single = clone_batch(data)
        single['data_samples'][0].set_metainfo(dict(prompt=prompt))
        want = predict(model, single)[0].pred_instances_3d
        assert len(want.scores_3d) > 0
        assert_same_detections(got.pred_instances_3d, want)


def test_the_reference_branch_keeps_the_single_sensor_names():
    model, cfg, pcr = built('routed')
    stock_cfg = cfg.model.copy()
    stock_cfg.type = 'TextConditioned3DDetector'
    for key in ('sensors', 'sensor_fusion', 'reference_sensor', 'sensor_dropout'):
        stock_cfg.pop(key)
    stock_cfg.data_preprocessor.type = 'Det3DDataPreprocessor'
    stock_cfg.data_preprocessor.pop('sensor_voxel_layers')
    single = MODELS.build(stock_cfg)
    missing, unexpected = model.load_state_dict(single.state_dict(), strict=False)
    assert not unexpected
    assert missing and all(k.startswith(('sensor_branches.', 'sensor_fusion.')) for k in missing)


def test_a_sparse_voxel_lidar_branch():
    model, cfg, pcr = built('concat', lidar_voxels=True)
    assert type(model.sensor_branches['lidar']['middle_encoder']).__name__ == 'SparseEncoder'
    model.train()
    data = batch([multi_sensor_frame(pcr, i) for i in range(2)])
    losses = model(**model.data_preprocessor(data, True), mode='loss')
    total = sum(v for k, v in losses.items() if 'loss' in k)
    assert torch.isfinite(total)
    total.backward()
    grads = [p.grad for p in model.sensor_branches['lidar'].parameters()]
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
    model.zero_grad()
    result = predict(model, batch([multi_sensor_frame(pcr, 0, lidar=False)]))[0]
    assert result.metainfo['sensors_used'] == ['radar']


def test_clear_errors():
    cfg, pcr = multi_sensor_model_cfg('ConcatConvSensorFusion')
    bad = cfg.model.copy()
    bad.sensor_fusion = dict(type='ConcatConvSensorFusion', out_channels=7)
    with pytest.raises(ValueError, match='out_channels=7 but the pts_backbone takes'):
        MODELS.build(bad)
    bad = cfg.model.copy()
    bad.sensors = dict(radar=bad.sensors['lidar'])
    with pytest.raises(ValueError, match="reference sensor 'radar' is the stock branch"):
        MODELS.build(bad)
    model, _, _ = built('concat')
    data = batch([multi_sensor_frame(pcr, 0)])
    data['inputs']['points_camera'] = data['inputs']['points_lidar']
    with pytest.raises(
        ValueError, match="has points_camera but sensor_voxel_layers has no 'camera'"
    ):
        model.data_preprocessor(data, False)


def test_a_heatmap_prior_reading_the_radar_motion_map_answers_k_prompts_as_k_single_runs():
    """The prior's motion map reads the radar points of each prompt's frame, also when the
    text-routed fusion expands K prompts of one frame (``predict_prompts``)."""
    cfg, pcr = multi_sensor_model_cfg(FUSIONS['routed'])
    cfg.model.heatmap_prior = dict(
        type='PromptHeatmapPrior',
        point_cloud_range=pcr,
        word_buckets=64,
        quantity_buckets=32,
        motion_map=dict(points_key='points', velocity_column=5, time_column=6),
    )
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    prior = model.heatmap_prior
    with torch.no_grad():  # as after some training: every term of the prior non-zero
        for layer in (prior.w_motion, prior.word_coefficients, prior.quantity_coefficients):
            torch.nn.init.normal_(layer.weight, std=0.2)
    model.eval()
    data = batch([multi_sensor_frame(pcr, 0)])
    prompts = ['the cars approaching us', 'the cars farther than 5 m moving away', 'any car']
    multi = model.predict_prompts(clone_batch(data), prompts)
    answers = []
    for prompt, got in zip(prompts, multi, strict=True):
        single = clone_batch(data)
        single['data_samples'][0].set_metainfo(dict(prompt=prompt))
        want = predict(model, single)[0].pred_instances_3d
        assert_same_detections(got.pred_instances_3d, want)
        answers.append(want.scores_3d)
    assert not all(torch.equal(answers[0], a) for a in answers[1:])  # the prompts differ
