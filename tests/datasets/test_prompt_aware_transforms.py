"""Prompt-aware augmentation keeps the prompt true: flips swap side words (or are skipped),
rotation / scaling / translation are frozen or rewritten per the prompt's constraints."""

import copy
import math

import numpy as np
import pytest
import torch
from mmdet3d.registry import DATASETS, TRANSFORMS
from mmdet3d.structures import LiDARInstance3DBoxes
from mmdet3d.structures.points import LiDARPoints
from mmengine.registry import init_default_scope

from t2r_plugin.datasets.prompt_tags import swap_sides
from t2r_plugin.datasets.synthetic import synthesize_frame
from t2r_plugin.datasets.synthetic.grammar import ObjectKinematics, parse_query, referents_of


def _dataset(root, ann_file, aug):
    init_default_scope('mmdet3d')
    pipeline = [
        dict(type='LoadTalk2RadarPoints'),
        dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
        aug,
        dict(
            type='Pack3DDetInputs',
            keys=['points', 'gt_bboxes_3d', 'gt_labels_3d'],
            meta_keys=(
                'prompt',
                'prompt_id',
                'frame_id',
                'pcd_horizontal_flip',
                'prompt_flip_skipped',
                'pcd_scale_factor',
                'pcd_rotation_angle',
                'pcd_trans',
                'prompt_frozen_aug',
            ),
        ),
    ]
    return DATASETS.build(
        dict(
            type='Talk2RadarDataset',
            data_root=root,
            ann_file=ann_file,
            pipeline=pipeline,
            filter_empty_gt=False,
        )
    )


def _scene(meta, seed):
    frame = synthesize_frame(int(meta['frame_id']), seed=seed)
    prompt = frame.prompts[int(meta['prompt_id'].split('_')[1])]
    return frame, prompt


def test_flip_rewrites_sides_and_keeps_the_referents(synthetic_set):
    """After a flip the rewritten prompt, evaluated on the flipped scene, selects exactly the
    original referents, and the flipped boxes are theirs."""
    np.random.seed(0)
    ds = _dataset(
        synthetic_set.root,
        synthetic_set.infos['train'],
        dict(type='PromptAwareRandomFlip3D', flip_ratio_bev_horizontal=1.0),
    )
    rewritten = 0
    for i in range(len(ds)):
        item = ds[i]
        meta = item['data_samples'].metainfo
        frame, prompt = _scene(meta, synthetic_set.seed)
        assert meta['pcd_horizontal_flip'] and not meta['prompt_flip_skipped']
        assert meta['prompt'] == swap_sides(prompt.text)[0]
        query = parse_query(meta['prompt'])
        if prompt.query.side in ('left', 'right'):
            rewritten += 1
            assert meta['prompt'] != prompt.text
            assert query.side == {'left': 'right', 'right': 'left'}[prompt.query.side]
        flipped = [o.kinematics.flipped() for o in frame.objects]
        assert referents_of(query, flipped) == prompt.referents
        # The unflipped text would now select other objects (or none) whenever it had a side.
        if prompt.query.side in ('left', 'right'):
            assert referents_of(parse_query(prompt.text), flipped) != prompt.referents
        boxes = item['data_samples'].gt_instances_3d.bboxes_3d.tensor.numpy()
        for box, k in zip(boxes, prompt.referents, strict=True):
            assert box[0] == pytest.approx(flipped[k].x, abs=0.05)
            assert box[1] == pytest.approx(flipped[k].y, abs=0.05)
        pts = item['inputs']['points'].numpy()
        np.testing.assert_allclose(pts[:, 1], -frame.points[:, 1], atol=1e-6)
        np.testing.assert_array_equal(pts[:, 4:], frame.points[:, 4:])  # radial speeds kept
    assert rewritten >= 3


def _results(prompt, y=5.0):
    pts = np.array(
        [[10.0, y, 0.0, 1.0, -2.0, 0.5, 0.0], [20.0, -y, 0.5, 2.0, 1.0, 0.0, -1.0]],
        dtype=np.float32,
    )
    boxes = LiDARInstance3DBoxes(torch.tensor([[10.0, y, -0.75, 4.2, 1.8, 1.5, 0.1]]))
    return dict(
        prompt=prompt,
        points=LiDARPoints(pts, points_dim=7),
        gt_bboxes_3d=boxes,
        gt_labels_3d=np.array([2]),
    )


def _flip(results, ratio=1.0):
    return TRANSFORMS.build(dict(type='PromptAwareRandomFlip3D', flip_ratio_bev_horizontal=ratio))(
        results
    )


@pytest.mark.parametrize(
    'prompt',
    [
        'the car right behind us, left of the truck',
        'the car that left the parking lot on the right',
    ],
)
def test_flip_is_skipped_for_ambiguous_prompts(prompt):
    out = _flip(_results(prompt))
    assert not out['pcd_horizontal_flip'] and out['prompt_flip_skipped']
    assert out['prompt'] == prompt
    assert out['points'].tensor[0, 1].item() == 5.0 and out['gt_bboxes_3d'].tensor[0, 1] == 5.0


def test_flip_without_side_words_keeps_the_prompt():
    out = _flip(_results('the two cars 10 to 20 m away approaching us'))
    assert (
        out['pcd_horizontal_flip']
        and out['prompt'] == 'the two cars 10 to 20 m away approaching us'
    )
    assert out['gt_bboxes_3d'].tensor[0, 1].item() == pytest.approx(-5.0)
    assert out['gt_bboxes_3d'].tensor[0, 6].item() == pytest.approx(-0.1)


def test_flip_probability_zero_and_vertical_refused():
    out = _flip(_results('the car on the left'), ratio=0.0)
    assert not out['pcd_horizontal_flip'] and out['prompt'] == 'the car on the left'
    with pytest.raises(ValueError, match='does not flip vertically'):
        TRANSFORMS.build(dict(type='PromptAwareRandomFlip3D', flip_ratio_bev_vertical=0.5))


def _rst(results, **kwargs):
    cfg = dict(
        type='PromptAwareGlobalRotScaleTrans',
        rot_range=[0.3, 0.3],
        scale_ratio_range=[1.05, 1.05],
        translation_std=[0.5, 0.5, 0.1],
    )
    cfg.update(kwargs)
    return TRANSFORMS.build(cfg)(results)


@pytest.mark.parametrize(
    'prompt, rot, scale, trans',
    [
        ('all the cars', True, True, True),
        ('the car approaching us', True, True, False),
        ('the cyclist crossing the road', False, True, False),
        ('the car on the left', False, True, False),
        ('the car in our lane', False, True, False),
        ('the car faster than 4 m/s', True, False, False),
        ('the car ten meters away', False, False, False),  # depth that cannot be rewritten
        ('the car on the left between 10 and 20 m away at about 5 m/s', False, False, False),
    ],
)
def test_rot_scale_trans_freezes_what_the_prompt_describes(prompt, rot, scale, trans):
    np.random.seed(1)
    out = _rst(_results(prompt))
    assert (out['pcd_rotation_angle'] != 0.0) == rot
    assert (out['pcd_scale_factor'] != 1.0) == scale
    assert bool(np.any(out['pcd_trans'] != 0)) == trans
    frozen = {op for op, on in (('rot', rot), ('scale', scale), ('trans', trans)) if not on}
    assert set(out['prompt_frozen_aug']) == frozen


def test_depth_prompt_is_rewritten_when_scaled(synthetic_set):
    """Scaling a depth prompt rewrites its metres; the rewritten prompt, evaluated on the
    scaled scene, selects exactly the original referents."""
    np.random.seed(0)
    aug = dict(
        type='PromptAwareGlobalRotScaleTrans',
        rot_range=[-0.5, 0.5],
        scale_ratio_range=[0.95, 1.05],
        translation_std=[0.3, 0.3, 0.0],
    )
    ds = _dataset(synthetic_set.root, synthetic_set.infos['train'], aug)
    checked = 0
    for i in range(len(ds)):
        item = ds[i]
        meta = item['data_samples'].metainfo
        frame, prompt = _scene(meta, synthetic_set.seed)
        if prompt.query.depth is None:
            continue
        s = meta['pcd_scale_factor']
        assert meta['pcd_rotation_angle'] == 0.0 and not np.any(meta['pcd_trans'])
        if prompt.query.speed is not None:
            assert s == 1.0 and meta['prompt'] == prompt.text
            continue
        assert s != 1.0 and meta['prompt'] != prompt.text
        query = parse_query(meta['prompt'])
        lo, hi = prompt.query.depth.interval()
        assert query.depth.interval() == pytest.approx((lo * s, hi * s), abs=0.006)
        scaled = [
            ObjectKinematics(o.category, o.center[0] * s, o.center[1] * s, *o.velocity)
            for o in frame.objects
        ]
        assert referents_of(query, scaled) == prompt.referents
        boxes = item['data_samples'].gt_instances_3d.bboxes_3d.tensor.numpy()
        for box, k in zip(boxes, prompt.referents, strict=True):
            assert box[0] == pytest.approx(scaled[k].x, abs=0.06)
        checked += 1
    assert checked >= 3


def test_frozen_table_is_configurable():
    np.random.seed(1)
    out = _rst(_results('the car on the left'), frozen=dict(position=()))
    assert out['pcd_rotation_angle'] != 0.0
    out = _rst(_results('the car 10 m away'), rewrite_depth=False)
    assert out['pcd_scale_factor'] == 1.0 and out['prompt'] == 'the car 10 m away'
    with pytest.raises(ValueError, match='rot / scale / trans'):
        TRANSFORMS.build(dict(type='PromptAwareGlobalRotScaleTrans', frozen=dict(depth=('shear',))))


def test_rotation_keeps_radial_speeds():
    """Rotation about the sensor keeps ranges, so the radial velocity columns stay valid."""
    np.random.seed(1)
    res = _results('all the cars')
    before = copy.deepcopy(res['points'].tensor)
    out = _rst(res, scale_ratio_range=[1.0, 1.0], translation_std=[0, 0, 0])
    after = out['points'].tensor
    np.testing.assert_allclose(
        np.linalg.norm(after[:, :2], axis=1), np.linalg.norm(before[:, :2], axis=1), rtol=1e-5
    )
    np.testing.assert_array_equal(after[:, 3:].numpy(), before[:, 3:].numpy())
    assert out['pcd_rotation_angle'] == pytest.approx(0.3)
    assert math.isclose(out['gt_bboxes_3d'].tensor[0, 6].item(), 0.4, abs_tol=1e-5)
