"""projects/TextCenterFormer: CenterFormer conditioned on the prompt (HDP / MHCA / GGF, Radar5 and
LiDAR), and the CPU implementations of CenterFormer's CUDA-only operations.

mmdet3d's CenterFormer ships only in mmdet3d's source repository. The configs are checked
without it; building and training them needs a checkout, named by ``T2R_CENTERFORMER_ROOT``
(the folder holding ``projects/CenterFormer``, e.g. a clone of mmdetection3d v1.4.0); without
it those tests are skipped with that reason.
"""

import importlib.util
import math
import os
import sys
from pathlib import Path

import pytest
import torch
from mmengine.config import Config
from mmengine.registry import RUNNERS

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.models.text_encoders import PAPER_TEXT_MODEL
from t2r_plugin.testing import short_run, single_thread, use_text_model, write_synthetic_set
from tests import REPO

PROJECT = REPO / 'projects' / 'TextCenterFormer'
CONFIGS = sorted((PROJECT / 'configs').glob('*.py'))
FUSIONS = {'ggf': 'GatedGraphFusion', 'hdp': 'HadamardFusion', 'mhca': 'CrossAttentionFusion'}
CHECKOUT = os.environ.get('T2R_CENTERFORMER_ROOT')
needs_checkout = pytest.mark.skipif(
    not (CHECKOUT and (Path(CHECKOUT) / 'projects' / 'CenterFormer' / 'centerformer').is_dir()),
    reason='mmdet3d CenterFormer checkout not given: set T2R_CENTERFORMER_ROOT to a clone of '
    'mmdetection3d v1.4.0 (projects/CenterFormer ships only in its source repository)',
)


def load_cpu_ops():
    """The operations module alone (the package's import installs them into CenterFormer)."""
    path = PROJECT / 'text_centerformer' / 'cpu_ops.py'
    spec = importlib.util.spec_from_file_location('text_centerformer_cpu_ops', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope='module')
def ops():
    return load_cpu_ops()


def test_dynamic_scatter_matches_a_loop(ops):
    gen = torch.Generator().manual_seed(0)
    feats = torch.rand(200, 4, generator=gen)
    coors = torch.randint(0, 4, (200, 3), generator=gen).int()
    coors[::17] = -1  # out of range: left out
    for reduce in ('mean', 'sum', 'max'):
        out, voxels = ops.dynamic_scatter_cpu(feats, coors, reduce)
        valid = (coors >= 0).all(1)
        keys = {tuple(c.tolist()) for c in coors[valid]}
        assert voxels.dtype == torch.int32 and {tuple(v.tolist()) for v in voxels} == keys
        for feat, voxel in zip(out, voxels, strict=True):
            members = feats[valid & (coors == voxel).all(1)]
            want = dict(mean=members.mean(0), sum=members.sum(0), max=members.max(0).values)
            torch.testing.assert_close(feat, want[reduce])
    with pytest.raises(ValueError, match='reduce_type'):
        ops.dynamic_scatter_cpu(feats, coors, 'min')


def test_boxes_iou3d_and_nms_use_gravity_centres(ops):
    boxes = torch.tensor(
        [
            [0.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.0],
            [0.0, 0.0, 1.0, 4.0, 2.0, 2.0, 0.0],  # half a height up: 8 m³ of 24
            [10.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.5],
        ]
    )
    iou = ops.boxes_iou3d_cpu(boxes, boxes)
    torch.testing.assert_close(iou[0], torch.tensor([1.0, 1 / 3, 0.0]), atol=1e-5, rtol=0)
    scores = torch.tensor([0.5, 0.9, 0.1])
    assert ops.nms_iou3d_cpu(boxes, scores, thresh=0.3).tolist() == [1, 2]  # 0 suppressed
    assert ops.nms_iou3d_cpu(boxes, scores, thresh=0.5).tolist() == [1, 0, 2]
    assert ops.nms_iou3d_cpu(boxes, scores, 0.5, pre_maxsize=2, post_max_size=1).tolist() == [1]


def test_deformable_attention_runs_and_backpropagates_on_the_cpu(ops):
    gen = torch.Generator().manual_seed(0)
    shapes = torch.tensor([[4, 6], [2, 3]])
    starts = torch.tensor([0, 24])
    value = torch.rand(2, 30, 2, 8, generator=gen, requires_grad=True)
    loc = torch.rand(2, 5, 2, 2, 3, 2, generator=gen, requires_grad=True)
    weights = torch.rand(2, 5, 2, 2, 3, generator=gen).softmax(-1)
    out = ops.MultiScaleDeformableAttnDispatch.apply(value, shapes, starts, loc, weights, 64)
    assert out.shape == (2, 5, 16)
    out.sum().backward()
    assert torch.isfinite(value.grad).all() and value.grad.abs().sum() > 0
    assert torch.isfinite(loc.grad).all()


def test_every_row_has_a_config_with_the_papers_settings():
    names = {p.name for p in CONFIGS}
    for sensor in ('radar5', 'lidar'):
        for fusion in FUSIONS:
            name = (
                f'centerformer_voxel01_second-attn_secfpn-attn_{fusion}_4xb4-cosine-80e_'
                f'talk2radar-{sensor}.py'
            )
            assert name in names
    for path in CONFIGS:
        cfg = Config.fromfile(str(path), import_custom_modules=False)
        imports = cfg.custom_imports.imports
        assert imports.index('projects.CenterFormer.centerformer') < imports.index(
            'projects.TextCenterFormer.text_centerformer'
        )
        assert 't2r_plugin' in imports and cfg.runner_type == 'Talk2RadarRunner'
        model = cfg.model
        assert model.type == 'TextConditioned3DDetector' and model.detector_type == 'CenterFormer'
        assert model.fuse_at == 'backbone_input' and model.fusion.in_channels == [256]
        assert model.fusion.stage.type == FUSIONS[path.name.split('_')[4]]
        assert model.text_encoder.model_name_or_path == PAPER_TEXT_MODEL
        assert model.middle_encoder.in_channels == cfg.num_point_features
        assert model.middle_encoder.sparse_shape == [41, 512, 512]  # 0.1 m voxels, 51.2 m
        assert cfg.optim_wrapper.optimizer.lr == 1e-3 and cfg.train_cfg.max_epochs == 80
        assert cfg.test_dataloader.dataset.ann_file == cfg.val_dataloader.dataset.ann_file


@pytest.fixture(scope='module')
def lidar_set(tmp_path_factory):
    return write_synthetic_set(tmp_path_factory.mktemp('lidar'), 12, seed=0, sensor='lidar')


@needs_checkout
@pytest.mark.slow
@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
def test_config_trains_and_predicts_with_a_checkout(
    path,
    synthetic_set,
    lidar_set,
    tiny_albert,
    tmp_path,
    monkeypatch,
    mmdet3d_scope,
):
    monkeypatch.syspath_prepend(CHECKOUT)  # projects.CenterFormer beside projects.TextCenterFormer
    cfg = use_text_model(Config.fromfile(str(path)), tiny_albert)
    head = sys.modules['projects.CenterFormer.centerformer.centerformer_head']
    assert hasattr(head.boxes_iou3d, 'cuda') and hasattr(head.nms_iou3d, 'cuda')  # CPU paths in
    # For CPU speed: 0.2 m voxels over 25.6 x 25.6 m (128 x 128 x 40, 32 x 32 heatmap cells).
    model = cfg.model
    pcr = [0.0, -12.8, -3.0, 25.6, 12.8, 2.0]
    voxel = [0.2, 0.2, 0.125]
    grid = [round((pcr[i + 3] - pcr[i]) / voxel[i]) for i in range(3)]
    for part in (model.data_preprocessor.voxel_layer, model.voxel_encoder):
        part.update(point_cloud_range=pcr, voxel_size=voxel)
    model.middle_encoder.sparse_shape = [grid[2] + 1, grid[1], grid[0]]
    model.train_cfg.update(grid_size=grid, point_cloud_range=pcr, voxel_size=voxel)
    model.test_cfg.update(pc_range=pcr[:2], voxel_size=voxel[:2], score_threshold=0.0)
    model.backbone.update(obj_num=100, score_threshold=0.0)
    data = lidar_set if path.name.endswith('-lidar.py') else synthetic_set
    short_run(cfg, data.root, tmp_path / 'work', iters=2)
    with single_thread():
        runner = RUNNERS.build(cfg)
        runner.train()
        losses = runner.message_hub.get_scalar('train/loss').data[0]
        iou_losses = runner.message_hub.get_scalar('train/0_iou_loss').data[0]
        batch = next(iter(runner.test_dataloader))
        runner.model.eval()
        with torch.no_grad():
            (out,) = runner.model.test_step(
                dict(
                    batch,
                    data_samples=batch['data_samples'][:1],
                    inputs=dict(points=batch['inputs']['points'][:1]),
                )
            )
        metrics = runner.test()
    assert all(math.isfinite(v) for v in losses)
    assert any(v > 0 for v in iou_losses)  # referents in range: IoU targets from boxes_iou3d
    assert len(out.pred_instances_3d.scores_3d) > 0  # decoded, NMS-ed boxes on the CPU
    assert out.metainfo['prompt'] == batch['data_samples'][0].metainfo['prompt']
    assert 'Talk2Radar/EAA/mAP_3d_R40' in metrics
