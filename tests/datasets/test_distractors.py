"""Frame distractors: the referents of a frame's other prompts that a prompt leaves out, read by
``Talk2RadarDataset(frame_distractors=True)`` and carried through the training pipeline."""

import copy
import os.path as osp

import mmengine
import numpy as np
import pytest
from mmdet3d.registry import DATASETS
from mmengine.config import Config
from mmengine.registry import init_default_scope

from t2r_plugin.datasets.distractors import (
    count_referents,
    distractor_class,
    distractor_label,
    frame_distractors,
    split_distractors,
)
from tests import REPO

CONFIG = osp.join(REPO, 'configs', '_base_', 'datasets', 'talk2radar.py')


def _obj(name, x):
    return dict(name=name, bbox_3d=[x, 1.0, 10.0, 4.0, 1.6, 1.8, 0.1])


def test_each_sample_gets_its_frames_other_referents_once():
    car1, car2, ped = _obj('Car', 1.0), _obj('Car', -3.0), _obj('Pedestrian', 2.0)
    samples = [
        dict(frame_id='a', instances=[car1]),
        dict(frame_id='a', instances=[car2, ped]),
        dict(frame_id='a', instances=[dict(car1)]),  # the same object, another prompt
        dict(frame_id='b', instances=[dict(car1)]),  # the same box in another frame
        dict(frame_id='b', instances=[]),
    ]
    out = frame_distractors(samples)
    names = [[(d['name'], d['bbox_3d'][0]) for d in row] for row in out]
    assert names[0] == [('Car', -3.0), ('Pedestrian', 2.0)]
    assert names[1] == [('Car', 1.0)]
    assert names[2] == names[0]
    assert names[3] == [] and names[4] == [('Car', 1.0)]


def test_labels_round_trip_and_stay_clear_of_minus_one():
    labels = np.arange(3)
    assert (distractor_label(labels) <= -2).all()
    assert (distractor_class(distractor_label(labels)) == labels).all()
    assert count_referents(np.array([0, 2, -2, -4])) == 2


@pytest.fixture(scope='module')
def cfg():
    init_default_scope('mmdet3d')
    return Config.fromfile(CONFIG)


def _dataset(cfg, synthetic_set, **overrides):
    ds_cfg = copy.deepcopy(cfg.train_dataloader.dataset)
    ds_cfg.update(data_root=synthetic_set.root, ann_file=synthetic_set.infos['train'], **overrides)
    return DATASETS.build(ds_cfg)


def test_the_dataset_adds_the_frames_other_referents_in_the_sensor_frame(cfg, synthetic_set):
    plain = _dataset(cfg, synthetic_set)
    with_d = _dataset(cfg, synthetic_set, frame_distractors=True)
    assert len(plain) == len(with_d) > 0
    infos = mmengine.load(synthetic_set.infos['train'])['data_list']
    frames = {}
    for info in infos:
        frames.setdefault(info['frame_id'], []).append(info)
    total = 0
    for i in range(len(with_d)):
        a, b = plain.get_data_info(i)['ann_info'], with_d.get_data_info(i)['ann_info']
        labels = b['gt_labels_3d']
        k = len(a['gt_labels_3d'])
        # the referents first, as without the option; then the distractors, negative labels
        assert (labels[:k] == a['gt_labels_3d']).all() and (labels[k:] <= -2).all()
        assert np.allclose(b['gt_bboxes_3d'].tensor[:k], a['gt_bboxes_3d'].tensor)
        distractors = b['gt_bboxes_3d'].tensor[k:].numpy()
        total += len(distractors)
        # every distractor is a referent of another prompt of the same frame (the same box in
        # the sensor frame) and none is one of this prompt's
        frame_id = with_d.get_data_info(i)['frame_id']
        others = [
            plain.get_data_info(j)['ann_info']['gt_bboxes_3d'].tensor.numpy()
            for j in range(len(plain))
            if plain.get_data_info(j)['frame_id'] == frame_id
        ]
        pool = np.concatenate(others) if others else np.zeros((0, 7))
        own = a['gt_bboxes_3d'].tensor.numpy()
        for box in distractors:
            assert np.abs(pool - box).max(1).min() < 1e-4
            assert len(own) == 0 or np.abs(own - box).max(1).min() > 1e-4
    assert total > 0  # the session set has frames whose prompts differ


def test_evaluation_reads_no_distractors(cfg, synthetic_set):
    ds_cfg = copy.deepcopy(cfg.val_dataloader.dataset)
    ds_cfg.update(
        data_root=synthetic_set.root, ann_file=synthetic_set.infos['val'], frame_distractors=True
    )
    ds = DATASETS.build(ds_cfg)
    for i in range(len(ds)):
        assert 'distractors' not in ds.get_data_info(i)


def test_the_training_pipeline_moves_and_filters_distractors_with_the_referents(cfg, synthetic_set):
    # the real training pipeline (flip, rotation / scale, range filter, shuffle, packing)
    ds = _dataset(cfg, synthetic_set, frame_distractors=True)
    seen = 0
    for i in range(len(ds)):
        info = ds.get_data_info(i)['ann_info']
        item = ds[i]
        gt = item['data_samples'].gt_instances_3d
        referents, distractors = split_distractors(gt)
        assert len(referents) <= count_referents(info['gt_labels_3d'])
        assert len(distractors) <= int((info['gt_labels_3d'] <= -2).sum())
        assert ((distractors.labels_3d >= 0) & (distractors.labels_3d < 3)).all()
        seen += len(distractors)
    assert seen > 0


def test_a_vod_info_file_adds_every_object_the_prompt_leaves_out(cfg, synthetic_set, vod_set):
    # the VoD layout of the same scenes holds every object of each frame
    vod = mmengine.load(vod_set.infos['train'])['data_list']
    every = {f['frame_id']: f['instances'] for f in vod}
    ds = _dataset(cfg, synthetic_set, frame_distractors=vod_set.infos['train'])
    plain = _dataset(cfg, synthetic_set)
    classes = list(ds.metainfo['classes'])
    for i in range(len(ds)):
        info = ds.get_data_info(i)
        labels = info['ann_info']['gt_labels_3d']
        k = count_referents(labels)
        assert k == len(plain.get_data_info(i)['ann_info']['gt_labels_3d'])
        configured = sum(o['name'] in classes for o in every[info['frame_id']])
        # referents + distractors = every object of a configured class, each once
        assert k + int((labels <= -2).sum()) == configured


def test_a_missing_or_foreign_distractor_file_is_a_clear_error(cfg, synthetic_set, tmp_path):
    from t2r_plugin.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match='frame_distractors info file not found'):
        _dataset(cfg, synthetic_set, frame_distractors=str(tmp_path / 'none.pkl'))
    with pytest.raises(InvalidInputError, match='expected "VoD"'):
        _dataset(cfg, synthetic_set, frame_distractors=synthetic_set.infos['val'])
    with pytest.raises(TypeError, match='frame_distractors must be a bool'):
        _dataset(cfg, synthetic_set, frame_distractors=1)


def test_a_second_annotation_of_a_referent_is_not_its_distractor():
    ref = _obj('Car', 1.0)
    moved = dict(ref, bbox_3d=[1.3] + ref['bbox_3d'][1:])  # 0.3 m away: the same car
    far = dict(ref, bbox_3d=[4.0] + ref['bbox_3d'][1:])
    out = frame_distractors([dict(frame_id='a', instances=[ref])], {'a': [moved, far]})
    assert [d['bbox_3d'][0] for d in out[0]] == [4.0]
