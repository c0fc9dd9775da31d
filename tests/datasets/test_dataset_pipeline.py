"""End to end: synth -> create-data -> Talk2RadarDataset with the real config pipelines ->
Det3DDataSample; the calibration chain, the prompt fields, filtering and the point loader."""

import copy
import os.path as osp

import mmengine
import numpy as np
import pytest
import torch
from mmcv.ops import points_in_boxes_cpu
from mmdet3d.registry import DATASETS, TRANSFORMS
from mmdet3d.structures import Det3DDataSample, LiDARInstance3DBoxes
from mmengine.config import Config
from mmengine.registry import init_default_scope

from t2r_plugin.datasets.prompt_tags import prompt_constraints, rescale_lengths, swap_sides
from t2r_plugin.datasets.synthetic import synthesize_frame
from t2r_plugin.datasets.synthetic.scene import SCAN_PERIOD
from t2r_plugin.errors import InvalidInputError
from tests import REPO

CONFIG = osp.join(REPO, 'configs', '_base_', 'datasets', 'talk2radar.py')
META_KEYS = (
    'sample_idx',
    'frame_id',
    'prompt',
    'prompt_id',
    'prompt_tags',
    'lidar2cam',
    'num_pts_feats',
    'point_feature_names',
    'box_type_3d',
    'box_mode_3d',
)


@pytest.fixture(scope='module')
def cfg():
    init_default_scope('mmdet3d')
    return Config.fromfile(CONFIG)


def _build(cfg, key, root, ann_file, **overrides):
    ds_cfg = copy.deepcopy(cfg[key].dataset)
    ds_cfg.update(data_root=root, ann_file=ann_file, **overrides)
    return DATASETS.build(ds_cfg)


def _loader_only(use_features=None):
    return [
        dict(type='LoadTalk2RadarPoints', use_features=use_features),
        dict(type='Pack3DDetInputs', keys=['points'], meta_keys=META_KEYS),
    ]


def test_test_pipeline_samples(cfg, synthetic_set):
    ds = _build(cfg, 'val_dataloader', synthetic_set.root, synthetic_set.infos['val'])
    infos = mmengine.load(synthetic_set.infos['val'])['data_list']
    assert len(ds) == len(infos)
    for i, raw in enumerate(infos):
        item = ds[i]
        sample = item['data_samples']
        assert isinstance(sample, Det3DDataSample)
        pts = item['inputs']['points']
        assert pts.dtype == torch.float32 and pts.ndim == 2 and pts.shape[1] == 7
        meta = sample.metainfo
        assert meta['prompt'] == raw['prompt'] and meta['prompt_id'] == raw['prompt_id']
        assert meta['prompt_tags'] == raw['prompt_tags'] and meta['frame_id'] == raw['frame_id']
        assert meta['sample_idx'] == raw['sample_idx']
        assert meta['point_feature_names'] == [
            'x',
            'y',
            'z',
            'RCS',
            'v_r',
            'v_r_compensated',
            'time',
        ]
        np.testing.assert_allclose(meta['lidar2cam'], raw['images']['CAM2']['lidar2cam'])
        gt = sample.eval_ann_info['gt_bboxes_3d']
        assert isinstance(gt, LiDARInstance3DBoxes) and len(gt) == len(raw['instances'])


def test_boxes_contain_their_points(cfg, synthetic_set):
    """The calibration chain: boxes converted camera -> radar with each frame's lidar2cam hold
    >= 90 % of their object's synthetic points.

    A moving object's earlier scans (time < 0) trail behind it by v * k * dt (up to 3 m for a
    car at 10 m/s over 5 scans), as in VoD's accumulated radar, so those points are checked
    after undoing the known displacement; current-scan points and stationary objects'
    points are checked as they are in the file.
    """
    checked = moving = 0
    for split in ('train', 'val'):  # the test split carries no labels
        ann = synthetic_set.infos[split]
        ds = _build(cfg, 'val_dataloader', synthetic_set.root, ann, pipeline=_loader_only())
        for i in range(len(ds)):
            item = ds[i]
            meta = item['data_samples'].metainfo
            frame = synthesize_frame(int(meta['frame_id']), seed=synthetic_set.seed)
            pts = item['inputs']['points'].numpy()
            np.testing.assert_array_equal(pts, frame.points)  # the file is the scene
            prompt = frame.prompts[int(meta['prompt_id'].split('_')[1])]
            assert meta['prompt'] == prompt.text
            boxes = item['data_samples'].eval_ann_info['gt_bboxes_3d']
            assert len(boxes) == len(prompt.referents)
            scan = -pts[:, 6]
            for j, obj_index in enumerate(prompt.referents):
                obj = frame.objects[obj_index]
                box = boxes.tensor[j].numpy()
                # Bottom centre, size and yaw survive label_2 -> info -> dataset.
                np.testing.assert_allclose(box[:3], obj.center, atol=0.05)
                np.testing.assert_allclose(box[3:6], obj.size, atol=1e-3)
                dyaw = (box[6] - obj.heading + np.pi) % (2 * np.pi) - np.pi
                assert abs(dyaw) < np.radians(1.5)
                own = frame.point_owner == obj_index
                vel = np.asarray(obj.velocity)
                undone = pts[own, :3].copy()
                undone[:, :2] += scan[own, None] * SCAN_PERIOD * vel[None]
                current = own & (scan == 0)
                one_box = boxes.tensor[j : j + 1].float()[None]
                fractions = []
                for cloud in (undone, pts[current, :3]):
                    if len(cloud):
                        inside = points_in_boxes_cpu(
                            torch.from_numpy(cloud).float()[None], one_box
                        )[0, :, 0]
                        fractions.append(inside.float().mean().item())
                if np.hypot(*vel) < 0.1:
                    inside = points_in_boxes_cpu(
                        torch.from_numpy(pts[own, :3]).float()[None], one_box
                    )[0, :, 0]
                    fractions.append(inside.float().mean().item())
                else:
                    moving += 1
                assert min(fractions) >= 0.9, (meta['prompt_id'], obj.category, fractions)
                checked += 1
    assert checked >= 40 and moving >= 10


def test_train_pipeline(cfg, synthetic_set):
    """The dataset base's train pipeline with its named rotation / scaling
    (``train_pipeline_rot_scale``: prompt-aware flip, then rot-scale-trans, range filters)
    yields data samples with boxes, 7-feature points and the (possibly rewritten) prompt."""
    np.random.seed(0)
    types = [t['type'] for t in cfg.train_pipeline_rot_scale]
    assert (
        types
        == [t['type'] for t in cfg.train_pipeline][:3]
        + ['PromptAwareGlobalRotScaleTrans']
        + [t['type'] for t in cfg.train_pipeline][3:]
    )  # right after the flip
    assert 'PromptAwareGlobalRotScaleTrans' not in [t['type'] for t in cfg.train_pipeline]
    ds = _build(
        cfg,
        'train_dataloader',
        synthetic_set.root,
        synthetic_set.infos['train'],
        pipeline=cfg.train_pipeline_rot_scale,
    )
    raw = {d['sample_idx']: d for d in mmengine.load(synthetic_set.infos['train'])['data_list']}
    flips = rotated = 0
    for _ in range(2):
        for i in range(len(ds)):
            item = ds[i]
            sample = item['data_samples']
            meta = sample.metainfo
            assert item['inputs']['points'].shape[1] == 7
            assert len(sample.gt_instances_3d.bboxes_3d) >= 1
            original = raw[meta['sample_idx']]['prompt']
            cons = prompt_constraints(original)
            expected = swap_sides(original)[0] if meta['pcd_horizontal_flip'] else original
            flips += meta['pcd_horizontal_flip'] and expected != original
            if meta['pcd_scale_factor'] == 1.0:
                assert meta['prompt'] == expected
            else:
                assert meta['prompt'] == rescale_lengths(expected, meta['pcd_scale_factor'])
            if cons.position or cons.depth:
                assert meta['pcd_rotation_angle'] == 0.0
            if cons.velocity:
                assert meta['pcd_scale_factor'] == 1.0
            if not (cons.position or cons.depth or cons.crossing):
                rotated += meta['pcd_rotation_angle'] != 0.0
    assert flips > 0 and rotated > 0


def test_filter_empty_gt_and_class_sets(cfg, synthetic_set):
    infos = mmengine.load(synthetic_set.infos['train'])['data_list']
    with_cyclist = sum(any(i['name'] == 'Cyclist' for i in d['instances']) for d in infos)
    assert 0 < with_cyclist < len(infos)
    train = _build(
        cfg,
        'train_dataloader',
        synthetic_set.root,
        synthetic_set.infos['train'],
        metainfo=dict(classes=['Cyclist']),
    )
    assert len(train) == with_cyclist  # prompts without a Cyclist referent are dropped
    assert train.metainfo['classes'] == ('Cyclist',) or list(train.metainfo['classes']) == [
        'Cyclist'
    ]
    evaluation = _build(
        cfg,
        'val_dataloader',
        synthetic_set.root,
        synthetic_set.infos['train'],
        metainfo=dict(classes=['Cyclist']),
    )
    assert len(evaluation) == len(infos)  # evaluation keeps every prompt
    for i in range(len(evaluation)):
        labels = evaluation.get_data_info(i)['eval_ann_info']['gt_labels_3d']
        assert np.all(labels == 0)
    # A class set outside the default three (VoD's 'truck') is accepted.
    other = _build(
        cfg,
        'val_dataloader',
        synthetic_set.root,
        synthetic_set.infos['train'],
        metainfo=dict(classes=['Car', 'truck']),
    )
    assert list(other.metainfo['classes']) == ['Car', 'truck']


def test_data_root_from_info_file(cfg, synthetic_set):
    ds_cfg = copy.deepcopy(cfg.val_dataloader.dataset)
    ds_cfg.update(data_root=None, ann_file=synthetic_set.infos['val'], pipeline=_loader_only())
    ds = DATASETS.build(ds_cfg)
    assert ds[0]['inputs']['points'].shape[1] == 7


def test_dataset_bad_info_files(cfg, synthetic_set, tmp_path):
    with pytest.raises(InvalidInputError, match='info file not found'):
        _build(cfg, 'val_dataloader', synthetic_set.root, str(tmp_path / 'none.pkl'))
    foreign = str(tmp_path / 'kitti.pkl')
    mmengine.dump(dict(metainfo=dict(dataset='KITTI'), data_list=[]), foreign)
    with pytest.raises(InvalidInputError, match=r'kitti.pkl: metainfo.dataset is .KITTI'):
        _build(cfg, 'val_dataloader', synthetic_set.root, foreign)
    broken = str(tmp_path / 'broken.pkl')
    mmengine.dump(dict(metainfo=dict(dataset='Talk2Radar'), data_list=[dict(frame_id='1')]), broken)
    with pytest.raises(InvalidInputError, match=r'broken.pkl: data_list\[0\] lacks'):
        _build(cfg, 'val_dataloader', synthetic_set.root, broken)


# --------------------------------------------------------------------------------------------
# the point loader


def _load(path, num_feats=7, **kwargs):
    loader = TRANSFORMS.build(dict(type='LoadTalk2RadarPoints', **kwargs))
    return loader(dict(lidar_points=dict(lidar_path=path, num_pts_feats=num_feats)))


def test_loader_selects_named_features(synthetic_set):
    path = osp.join(synthetic_set.root, 'radar_5frames', 'training', 'velodyne', '00000.bin')
    full = np.fromfile(path, dtype=np.float32).reshape(-1, 7)
    out = _load(path, use_features=['x', 'y', 'z', 'rcs', 'v_r_compensated', 'time'])
    assert out['point_feature_names'] == ['x', 'y', 'z', 'RCS', 'v_r_compensated', 'time']
    np.testing.assert_array_equal(out['points'].tensor.numpy(), full[:, [0, 1, 2, 3, 5, 6]])
    with pytest.raises(InvalidInputError, match="feature 'doppler' not among"):
        _load(path, use_features=['x', 'y', 'z', 'doppler'])
    with pytest.raises(ValueError, match='must start with x, y, z'):
        _load(path, use_features=['RCS', 'x', 'y', 'z'])
    with pytest.raises(
        InvalidInputError, match='info says 7 features per point but feature_names has 4'
    ):
        _load(path, feature_names=['x', 'y', 'z', 'i'])


def test_loader_validates_points(tmp_path):
    good = np.arange(35, dtype=np.float32).reshape(5, 7)
    good[:, 6] = [0, -1, -2, 0, -1]  # the time column holds scan indices
    path = str(tmp_path / 'p.bin')
    bad = good.copy()
    bad[1, 3] = np.nan
    bad[4, 0] = np.inf
    bad.tofile(path)
    with pytest.raises(InvalidInputError, match=r'p.bin: 2 of 5 points hold NaN or inf'):
        _load(path)
    out = _load(path, nonfinite='drop')  # documented fallback, counted
    assert out['num_dropped_points'] == 2 and out['points'].shape[0] == 3
    np.testing.assert_array_equal(out['points'].tensor.numpy(), good[[0, 2, 3]])
    open(path, 'wb').close()
    with pytest.raises(InvalidInputError, match=r'p.bin: empty point cloud'):
        _load(path)
    assert _load(path, allow_empty=True)['points'].shape == (0, 7)
    good[:, :4].tofile(path)  # a LiDAR-sized file where radar is expected
    with pytest.raises(InvalidInputError, match='p.bin: size 80 bytes is not a multiple of 7'):
        _load(path)
    assert _load(path, num_feats=4)['points'].shape == (5, 4)
    with pytest.raises(InvalidInputError, match=r'missing.bin: point file not found'):
        _load(str(tmp_path / 'missing.bin'))
