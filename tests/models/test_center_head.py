"""CenterHeadNoVelocity: mmdet3d's CenterHead on 7-d (velocity-free) boxes."""

import pytest
import torch
from mmdet3d.registry import MODELS
from mmdet3d.structures import LiDARInstance3DBoxes
from mmengine.structures import InstanceData

import t2r_plugin  # noqa: F401  (registration)


def head_cfg(with_vel):
    common = dict(reg=(2, 2), height=(1, 2), dim=(3, 2), rot=(2, 2))
    if with_vel:
        common['vel'] = (2, 2)
    return dict(
        type='CenterHead' if with_vel else 'CenterHeadNoVelocity',
        in_channels=16,
        tasks=[
            dict(num_class=1, class_names=['Pedestrian']),
            dict(num_class=2, class_names=['Cyclist', 'Car']),
        ],
        common_heads=common,
        share_conv_channel=8,
        bbox_coder=dict(
            type='CenterPointBBoxCoder',
            pc_range=[0, -6.4],
            max_num=50,
            post_center_range=[-5, -12, -10, 18, 12, 10],
            score_threshold=0.0,
            out_size_factor=2,
            voxel_size=[0.2, 0.2],
            code_size=9 if with_vel else 7,
        ),
        separate_head=dict(type='SeparateHead', init_bias=-2.19, final_kernel=3),
        loss_cls=dict(type='mmdet.GaussianFocalLoss', reduction='mean'),
        loss_bbox=dict(type='mmdet.SmoothL1Loss', reduction='mean', loss_weight=0.25),
        norm_bbox=True,
        train_cfg=dict(
            grid_size=[64, 64, 1],
            voxel_size=[0.2, 0.2, 5],
            out_size_factor=2,
            dense_reg=1,
            gaussian_overlap=0.1,
            max_objs=20,
            min_radius=2,
            point_cloud_range=[0, -6.4, -3, 12.8, 6.4, 2],
            code_weights=[1.0] * 8 + ([0.0, 0.0] if with_vel else []),
        ),
        test_cfg=dict(
            post_center_limit_range=[-5, -12, -10, 18, 12, 10],
            max_per_img=50,
            max_pool_nms=False,
            min_radius=[1, 1],
            score_threshold=0.0,
            pc_range=[0, -6.4],
            out_size_factor=2,
            voxel_size=[0.2, 0.2],
            nms_type='rotate',
            pre_max_size=100,
            post_max_size=20,
            nms_thr=0.2,
        ),
    )


pytestmark = pytest.mark.usefixtures('mmdet3d_scope')


def gt(box_dim):
    boxes = torch.tensor(
        [
            [4.0, 1.0, -1.0, 4.2, 1.8, 1.6, 0.3, 0.0, 0.0],
            [8.0, -2.0, -1.0, 0.7, 0.6, 1.7, -1.0, 0.0, 0.0],
        ]
    )[:, :box_dim]
    inst = InstanceData()
    inst.bboxes_3d = LiDARInstance3DBoxes(boxes, box_dim=box_dim)
    inst.labels_3d = torch.tensor([2, 0])
    return inst


def test_loss_equals_the_stock_head_with_zero_velocity_weights():
    torch.manual_seed(0)
    ours = MODELS.build(head_cfg(with_vel=False))
    stock = MODELS.build(head_cfg(with_vel=True))
    missing, unexpected = stock.load_state_dict(ours.state_dict(), strict=False)
    assert not unexpected and all('.vel.' in k for k in missing)
    feats = [torch.randn(2, 16, 32, 32)]
    loss_ours = ours.loss_by_feat(ours(feats), [gt(7), gt(7)])
    loss_stock = stock.loss_by_feat(stock(feats), [gt(9), gt(9)])
    assert set(loss_ours) == set(loss_stock)
    for key in loss_ours:
        assert torch.allclose(loss_ours[key], loss_stock[key]), key
    assert float(loss_ours['task1.loss_bbox']) > 0


def test_predicts_seven_dimensional_boxes_and_applies_the_heatmap_prior():
    head = MODELS.build(head_cfg(with_vel=False))
    head.init_weights()
    for task_head in head.task_heads:
        assert torch.allclose(task_head.heatmap[-1].bias, torch.tensor(-2.19))
    head.eval()
    from mmdet3d.structures import Det3DDataSample

    sample = Det3DDataSample(metainfo=dict(box_type_3d=LiDARInstance3DBoxes))
    with torch.no_grad():
        results = head.predict([torch.randn(1, 16, 32, 32)], [sample])
    assert results[0].bboxes_3d.tensor.shape[1] == 7


def test_rejects_a_velocity_branch():
    cfg = head_cfg(with_vel=True)
    cfg['type'] = 'CenterHeadNoVelocity'
    with pytest.raises(ValueError, match='remove `vel`'):
        MODELS.build(cfg)


@pytest.mark.parametrize('std, bounded', [(1e-3, True), (None, False)])
def test_small_final_conv_init_starts_at_the_heatmap_prior(std, bounded):
    torch.manual_seed(0)
    cfg = head_cfg(with_vel=False)
    cfg['final_conv_std'] = std
    head = MODELS.build(cfg)
    head.init_weights()
    head.train()
    feats = [torch.randn(2, 16, 32, 32) * 3]
    preds = head(feats)
    heat = torch.cat([p[0]['heatmap'].flatten() for p in preds])
    loss = head.loss_by_feat(preds, [gt(7), gt(7)])
    heat_loss = sum(float(v) for k, v in loss.items() if 'heatmap' in k)
    if bounded:  # every logit at the prior: p = sigmoid(-2.19) ~ 0.1, a focal loss of O(10)
        assert float((heat + 2.19).abs().max()) < 0.5
        assert heat_loss < 100
    else:  # mmdet3d's Kaiming fan-out init: logits far from the prior
        assert float((heat + 2.19).abs().max()) > 2


def test_authors_init_leaves_the_task_heads_as_built():
    """``init_task_heads=False``: stock mmdet3d's / the authors' fork's behaviour."""
    torch.manual_seed(0)
    cfg = head_cfg(with_vel=False)
    cfg['init_task_heads'] = False
    head = MODELS.build(cfg)
    built = {k: v.clone() for k, v in head.task_heads.state_dict().items()}
    head.init_weights()
    after = head.task_heads.state_dict()
    assert all(torch.equal(built[k], after[k]) for k in built)
    for task_head in head.task_heads:  # no heatmap prior: PyTorch's default conv bias
        assert not torch.allclose(task_head.heatmap[-1].bias, torch.tensor(-2.19))
    # stock mmdet3d's CenterHead never applies the heatmap prior either
    stock = MODELS.build(head_cfg(with_vel=True))
    stock_built = {k: v.clone() for k, v in stock.task_heads.state_dict().items()}
    stock.init_weights()
    assert all(torch.equal(stock_built[k], v) for k, v in stock.task_heads.state_dict().items())
    for task_head in stock.task_heads:
        assert not torch.allclose(task_head.heatmap[-1].bias, torch.tensor(-2.19))
