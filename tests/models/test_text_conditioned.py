"""Text conditioning by config of four stock mmdet3d detectors, and multi-prompt inference.

Every model is built with the registry from the real Talk2Radar configs in
``configs/text_conditioned/`` (whose model sides inherit the stock model configs through
``mmdet3d::``); only the point-cloud range is cropped for speed (see
``t2r_plugin.testing.crop_point_cloud_range`` for why and what is re-derived).
"""

import pytest
import torch
from mmdet3d.models.detectors import CenterPoint, VoxelNet
from mmdet3d.registry import MODELS
from mmengine.config import Config
from mmengine.optim import OptimWrapper

import t2r_plugin  # noqa: F401  (registration, spconv CPU backward fix)
from t2r_plugin.models import TextConditionedMixin
from t2r_plugin.testing import (
    assert_same_detections,
    crop_point_cloud_range,
    load_config,
    model_point_features,
    synthetic_frame,
)
from tests import REPO
from tests.models._text_detectors import (
    BOX_DIM,
    CAR_LABEL,
    CROPS,
    MODEL_SIDES,
    PROMPTS,
    TEXT_CONFIGS,
)

STOCK_CLASS = {
    'pointpillars': VoxelNet,
    'second': VoxelNet,
    'centerpoint_pillar': CenterPoint,
    'centerpoint_voxel': CenterPoint,
}
_MODELS = {}


pytestmark = pytest.mark.usefixtures('mmdet3d_scope')


def built(name):
    """(model, cfg, point-cloud range), built once per detector for the whole module."""
    if name not in _MODELS:
        cfg = load_config(REPO / TEXT_CONFIGS[name])
        pcr = crop_point_cloud_range(cfg.model, CROPS[name], fast_test=True)
        torch.manual_seed(0)
        model = MODELS.build(cfg.model)
        model.init_weights()
        _MODELS[name] = (model, cfg, pcr)
    return _MODELS[name]


def frames(name, pcr, cfg, n):
    return [
        synthetic_frame(
            pcr,
            model_point_features(cfg.model),
            prompt=PROMPTS[i % len(PROMPTS)],
            seed=i,
            label=CAR_LABEL[name],
            box_dim=BOX_DIM[name],
        )
        for i in range(n)
    ]


def batch(items):
    return dict(inputs=dict(points=[p for p, _ in items]), data_samples=[s for _, s in items])


def neck_of(model):
    return model.neck if hasattr(model, 'neck') else model.pts_neck


@pytest.mark.parametrize('name', list(TEXT_CONFIGS))
def test_config_inherits_the_stock_config(name):
    assert "_base_ = ['mmdet3d::" in (REPO / MODEL_SIDES[name]).read_text()
    cfg = Config.fromfile(str(REPO / TEXT_CONFIGS[name]))
    assert cfg.default_scope == 'mmdet3d'
    assert cfg.custom_imports == dict(imports=['t2r_plugin'], allow_failed_imports=False)
    assert cfg.model.type == 'TextConditioned3DDetector'
    # everything else of the model is the stock detector's
    assert cfg.model.detector_type in ('VoxelNet', 'CenterPoint')
    assert 'data_preprocessor' in cfg.model and cfg.model.data_preprocessor.voxel


@pytest.mark.parametrize('name', list(TEXT_CONFIGS))
def test_detector_trains_a_step_and_predicts_with_prompts(name):
    model, cfg, pcr = built(name)
    assert isinstance(model, STOCK_CLASS[name]) and isinstance(model, TextConditionedMixin)

    # The stock model's parameters keep their names and shapes: stock checkpoints load.
    stock_cfg = cfg.model.copy()
    stock_cfg.type = stock_cfg.pop('detector_type')
    for key in ('text_encoder', 'fusion'):
        stock_cfg.pop(key)
    stock = MODELS.build(stock_cfg)
    ours = model.state_dict()
    for key, value in stock.state_dict().items():
        assert key in ours and ours[key].shape == value.shape, key
    missing, unexpected = model.load_state_dict(stock.state_dict(), strict=False)
    assert not unexpected
    assert all(k.startswith(('text_encoder.', 'text_fusion.')) for k in missing)

    # one training step on two frames with different prompts
    model.train()
    items = frames(name, pcr, cfg, 2)
    optim = OptimWrapper(torch.optim.AdamW(model.parameters(), lr=1e-3))
    fusion_before = [p.detach().clone() for p in model.text_fusion.parameters()]
    text_before = [p.detach().clone() for p in model.text_encoder.parameters()][:3]
    log = model.train_step(batch(items), optim)
    assert torch.isfinite(log['loss'])
    assert any(k.endswith('loss_bbox') and float(v) > 0 for k, v in log.items())
    changed = [
        not torch.equal(a, b)
        for a, b in zip(fusion_before, model.text_fusion.parameters(), strict=True)
    ]
    assert all(changed)  # every fusion weight (incl. the text projection) was trained
    # the first three parameters only (text_before is a prefix)
    for a, b in zip(text_before, model.text_encoder.parameters(), strict=False):
        assert torch.equal(a, b)  # the frozen text encoder was not

    # prediction, and the prompt changes what the neck sees
    model.eval()
    captured = []
    handle = neck_of(model).register_forward_hook(lambda m, a, out: captured.append(a[0]))
    try:
        with torch.no_grad():
            results = model.test_step(batch(items[:1]))
            other = items[0][1].clone()
            other.set_metainfo(dict(prompt='the bus parked far behind on the left'))
            model.test_step(batch([(items[0][0], other)]))
    finally:
        handle.remove()
    assert len(results) == 1
    pred = results[0].pred_instances_3d
    assert len(pred.bboxes_3d) == len(pred.scores_3d) == len(pred.labels_3d) > 0
    assert torch.isfinite(pred.bboxes_3d.tensor).all()
    assert results[0].metainfo['prompt'] == PROMPTS[0]
    assert any(not torch.allclose(a, b) for a, b in zip(captured[0], captured[1], strict=True))


@pytest.mark.parametrize('name', ['pointpillars', 'centerpoint_pillar'])
def test_multi_prompt_inference_equals_single_prompt_runs(name):
    model, cfg, pcr = built(name)
    model.eval()
    points, sample = frames(name, pcr, cfg, 1)[0]
    prompts = PROMPTS + ['any car']

    calls = {'backbone': [], 'neck': []}
    hooks = [
        getattr(model, model.backbone_attr).register_forward_hook(
            lambda m, a, out: calls['backbone'].append(a[0].shape[0])
        ),
        neck_of(model).register_forward_hook(
            lambda m, a, out: calls['neck'].append(a[0][0].shape[0])
        ),
    ]
    try:
        multi = model.predict_prompts(
            batch([(points, sample)]), prompts, prompt_ids=[f'p{i}' for i in range(len(prompts))]
        )
    finally:
        for h in hooks:
            h.remove()
    assert calls == {'backbone': [1], 'neck': [len(prompts)]}  # point branch once, K heads
    assert [r.metainfo['prompt'] for r in multi] == prompts
    assert [r.metainfo['prompt_id'] for r in multi] == ['p0', 'p1', 'p2', 'p3']

    with torch.no_grad():
        for prompt, got in zip(prompts, multi, strict=True):
            single_sample = sample.clone()
            single_sample.set_metainfo(dict(prompt=prompt))
            want = model.test_step(batch([(points, single_sample)]))[0].pred_instances_3d
            got = got.pred_instances_3d
            assert len(want.scores_3d) > 0
            assert_same_detections(got, want)
    # different prompts give different detections
    a, b = (multi[i].pred_instances_3d.scores_3d for i in (0, 1))
    assert a.shape != b.shape or not torch.allclose(a, b)


def test_clear_errors():
    model, cfg, pcr = built('pointpillars')
    model.eval()
    ((points, sample),) = frames('pointpillars', pcr, cfg, 1)
    no_prompt = sample.clone()
    no_prompt.set_metainfo(dict(prompt=None))
    with pytest.raises(ValueError, match="data sample 0 has no string metainfo\\['prompt'\\]"):
        model.test_step(batch([(points, no_prompt)]))
    data = model.data_preprocessor(batch([(points, sample)]), False)
    with pytest.raises(RuntimeError, match='without prompts'):
        model.extract_feat(data['inputs'])
    with model.text_conditioning([sample]):  # the documented way to call extract_feat
        feats = model.extract_feat(data['inputs'])
    assert feats[0].shape[0] == 1
    with pytest.raises(ValueError, match='one frame'):
        model.predict_prompts(batch([(points, sample), (points, sample)]), ['a'])
    with pytest.raises(KeyError, match='not a registered'):
        MODELS.build(
            dict(
                type='TextConditioned3DDetector',
                detector_type='NoSuchNet',
                text_encoder=dict(type='HFTextEncoder'),
                fusion=dict(),
            )
        )


def test_fusion_channels_come_from_the_backbone_config():
    _, cfg, _ = built('second')
    model, _, _ = built('second')
    assert (
        [f.in_channels for f in model.text_fusion.fusions]
        == list(cfg.model.backbone.out_channels)
        == [128, 256]
    )
    assert all(f.text_channels == 384 for f in model.text_fusion.fusions)


def test_copies_keep_their_own_conditioning_and_tensor_mode_works():
    # mmengine's EMA hook deep-copies the model; the copy's backbone hook must read the copy.
    import copy
    import pickle

    model, cfg, pcr = built('pointpillars')
    model.eval()
    twin = copy.deepcopy(model)
    hook = next(iter(twin.backbone._forward_hooks.values()))
    assert hook.__self__ is twin
    restored = pickle.loads(pickle.dumps(model))
    assert type(restored) is type(model)

    ((points, sample),) = frames('pointpillars', pcr, cfg, 1)
    outs, want = [], []
    for net, results in ((twin, outs), (model, want)):
        # fresh voxels per run: the stock (legacy) PillarFeatureNet edits them in place
        data = net.data_preprocessor(batch([(points, sample)]), False)
        with torch.no_grad():
            results.extend(net(data['inputs'], data['data_samples'], mode='tensor'))
    for a, b in zip(outs, want, strict=True):  # (cls, bbox, dir) scores per level
        assert all(torch.allclose(x, y) for x, y in zip(a, b, strict=True))
