"""``VoDMetric``: the official VoD evaluation on every object of each frame, through mmengine's
``Evaluator``, equal to vod-tudelft on the label files it writes."""

import math
import os
import os.path as osp

import numpy as np
import pytest
import torch
from mmdet3d.registry import DATASETS, METRICS
from mmdet3d.structures import Det3DDataSample, LiDARInstance3DBoxes
from mmengine.evaluator import Evaluator
from mmengine.structures import InstanceData

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.datasets.vod_converter import create_info_files
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import read_label_file
from t2r_plugin.testing import run_vod_devkit

CLASSES = ('Pedestrian', 'Cyclist', 'Car')
#: What VoD label files hold besides the benchmark classes: a DontCare region, a neighbour
#: class (Van for Car), other VoD classes; the devkit's rules for them must hold.
EXTRA_LINES = (
    'DontCare -1 -1 -10 700.00 560.00 1100.00 700.00 -1 -1 -1 -1000 -1000 -1000 -10',
    'Van 0 0 0.10 800.00 560.00 900.00 640.00 2.10 1.90 4.80 2.00 1.70 12.00 0.05',
    'bicycle 0 1 -1.20 300.00 600.00 340.00 660.00 1.00 0.50 1.70 -5.00 1.60 14.00 1.57',
    'rider 0 2 0.30 1200.00 580.00 1240.00 650.00 1.70 0.60 0.60 6.00 1.60 22.00 0.00',
)


pytestmark = pytest.mark.usefixtures('mmdet3d_scope')


@pytest.fixture
def vod_with_other_classes(vod_set, tmp_path):
    """A copy of the VoD set whose training label files also hold the other VoD classes, and
    its VoD infos."""
    data = vod_set.copy_to(tmp_path / 'vod')
    for k, frame_id in enumerate(data.split_ids('train')):
        with open(osp.join(data.frame_dir('label_2'), frame_id + '.txt'), 'a') as f:
            f.write(EXTRA_LINES[k % len(EXTRA_LINES)] + '\n')
    return create_info_files(
        data.root, 'radar_5frames', str(tmp_path / 'infos'), with_prompts=False
    )


def detections(ann_file, seed=0):
    """Noisy detections of every configured object (some missed, some of the wrong class),
    plus false positives, as a detector's ``Det3DDataSample`` outputs (sensor frame)."""
    ds = DATASETS.build(dict(type='VoDDataset', ann_file=ann_file, test_mode=True))
    rng = np.random.default_rng(seed)
    samples = []
    for i in range(len(ds)):
        info = ds.get_data_info(i)
        gt = info['eval_ann_info']
        boxes = gt['gt_bboxes_3d'].tensor.numpy().copy()
        labels = gt['gt_labels_3d'].copy()
        keep = rng.random(len(boxes)) > 0.15
        boxes, labels = boxes[keep], labels[keep]
        boxes[:, :3] += rng.normal(0, 0.15, (len(boxes), 3))
        boxes[:, 3:6] *= rng.uniform(0.85, 1.15, (len(boxes), 3))
        boxes[:, 6] += rng.normal(0, 0.3, len(boxes))
        wrong = rng.random(len(labels)) < 0.1
        labels[wrong] = rng.integers(0, 3, wrong.sum())
        fps = np.column_stack(
            [
                rng.uniform(5, 45, 3),
                rng.uniform(-10, 10, 3),
                np.full(3, -1.5),
                np.tile([4.0, 1.8, 1.6], (3, 1)),
                rng.uniform(-np.pi, np.pi, 3),
            ]
        )
        boxes = np.concatenate([boxes, fps])
        labels = np.concatenate([labels, rng.integers(0, 3, 3)])
        sample = Det3DDataSample(metainfo=dict(sample_idx=info['sample_idx']))
        sample.pred_instances_3d = InstanceData(
            bboxes_3d=LiDARInstance3DBoxes(torch.tensor(boxes, dtype=torch.float32)),
            scores_3d=torch.tensor(rng.random(len(boxes)), dtype=torch.float32),
            labels_3d=torch.tensor(labels),
        )
        samples.append(sample)
    return ds, samples


def evaluate(samples, classes=CLASSES, batch=4, **cfg):
    evaluator = Evaluator(METRICS.build(dict(type='VoDMetric', **cfg)))
    evaluator.dataset_meta = dict(classes=list(classes))
    for i in range(0, len(samples), batch):
        evaluator.process(data_samples=samples[i : i + batch])
    return evaluator.evaluate(len(samples))


def test_equals_the_official_devkit_on_the_files_it_writes(vod_with_other_classes, tmp_path):
    ann_file = vod_with_other_classes['train']
    ds, samples = detections(ann_file)
    gt_dir, pred_dir = str(tmp_path / 'gt'), str(tmp_path / 'pred')
    res = evaluate(
        samples,
        ann_file=ann_file,
        gt_label_dir=gt_dir,
        pred_label_dir=pred_dir,
        devkit='pypi-1.0.3',  # the devkit installed in the test run
    )
    frame_ids = [ds.get_data_info(i)['frame_id'] for i in range(len(ds))]
    assert sorted(os.listdir(gt_dir)) == sorted(f + '.txt' for f in frame_ids)
    # the ground truth written is every object of each frame: label_2 as it is
    label_dir = osp.join(ds.metainfo['data_root'], 'radar_5frames', 'training', 'label_2')
    for frame_id in frame_ids:
        written = read_label_file(osp.join(gt_dir, frame_id + '.txt'))
        original = read_label_file(osp.join(label_dir, frame_id + '.txt'))
        assert [o.name for o in written] == [o.name for o in original]
    pytest.importorskip('vod.evaluation')
    devkit = run_vod_devkit(gt_dir, pred_dir)
    assert len(devkit) == 2 * 3 * 4 * 2  # areas x classes x (3D, BEV, 2D, AOS) x (R11, R40)
    bad = {
        k: (res[f'VoD/{k}'], v)
        for k, v in devkit.items()
        if not (math.isnan(v) and math.isnan(res[f'VoD/{k}'])) and abs(res[f'VoD/{k}'] - v) > 1e-9
    }
    assert not bad, f'figures differing from the devkit (ours, devkit): {bad}'
    values = np.array(list(devkit.values()))
    assert ((values > 1) & (values < 99)).sum() > len(values) // 2  # not a trivial case
    for area in ('EAA', 'DCA'):
        for name in ('mAP_3d', 'mAP_bev', 'mAP_2d', 'mAOS'):
            for r in ('R11', 'R40'):
                per_class = [
                    res[f'VoD/{area}/{c}_{name[4:] if name != "mAOS" else "aos"}_{r}']
                    for c in CLASSES
                ]
                assert res[f'VoD/{area}/{name}_{r}'] == pytest.approx(np.mean(per_class))
    assert res['VoD/num_samples'] == len(ds)
    assert res['VoD/EAA/Car_num_gt'] > res['VoD/DCA/Car_num_gt'] > 0
    assert all(type(v) in (int, float) for v in res.values())


def test_refuses_talk2radar_infos_and_asks_for_known_metrics(synthetic_set):
    with pytest.raises(ValueError, match='metrics must be a non-empty subset'):
        METRICS.build(dict(type='VoDMetric', ann_file='x.pkl', metrics=['iou']))
    metric = METRICS.build(dict(type='VoDMetric', ann_file=synthetic_set.infos['val']))
    metric.dataset_meta = dict(classes=list(CLASSES))
    with pytest.raises(InvalidInputError, match="metainfo.dataset is 'Talk2Radar'"):
        metric.process({}, [dict(sample_idx=0, pred_instances_3d={})])


def test_format_only_writes_the_test_split_predictions(vod_set, tmp_path):
    """VoD's test split has no labels: ``format_only`` writes one label file per frame."""
    ds, samples = detections(vod_set.infos['test'])
    out = tmp_path / 'submission'
    res = evaluate(
        samples, ann_file=vod_set.infos['test'], format_only=True, submission_dir=str(out)
    )
    assert res == {'VoD/num_samples': len(ds)}  # nothing to compute without ground truth
    frame_ids = vod_set.split_ids('test')
    # one file per frame, and the marker that lets a later format_only replace the folder
    assert sorted(os.listdir(out)) == sorted([f + '.txt' for f in frame_ids] + ['.t2r-submission'])
    written = [read_label_file(str(out / f'{f}.txt'), prediction=True) for f in frame_ids]
    assert sum(len(w) for w in written) > 0
    assert all(o.score is not None for w in written for o in w)
    with pytest.raises(ValueError, match='VoDMetric: format_only=True needs submission_dir'):
        METRICS.build(dict(type='VoDMetric', format_only=True))
