"""Talk2CarMetric: BEV / 3D AP_A / AP_B of the referred objects, checked on hand-made cases.

The IoUs come from mmdet3d's box ops and are checked against closed forms; AP values are
worked out by hand for small precision / recall curves; the metric runs on the info files of a
converted synthetic Talk2Car split.
"""

import pickle

import numpy as np
import pytest
import torch
from mmdet3d.structures import LiDARInstance3DBoxes

from t2r_plugin.evaluation.functional.talk2car_eval import (
    DEFAULT_IOU_THRESHOLDS,
    average_precision,
    box_ious,
    iou_group,
    match_commands,
    referent_boxes,
    top1_hits,
)
from t2r_plugin.evaluation.metrics import Talk2CarMetric

CAR = [0.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0]  # bottom centre, l, w, h, yaw


def predictions(boxes, scores, labels=None):
    boxes = torch.as_tensor(np.asarray(boxes, dtype=np.float32).reshape(-1, 7))
    return dict(
        bboxes_3d=LiDARInstance3DBoxes(boxes),
        scores_3d=torch.as_tensor(scores, dtype=torch.float32),
        labels_3d=torch.as_tensor(labels if labels is not None else [0] * len(boxes)),
    )


def run_metric(ann_file, per_sample, **kwargs):
    metric = Talk2CarMetric(ann_file=ann_file, **kwargs)
    metric.process({}, [dict(sample_idx=i, pred_instances_3d=p) for i, p in enumerate(per_sample)])
    return metric.compute_metrics(metric.results)


def test_ious_have_their_closed_forms():
    shifted = [2.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0]  # half a length along x: 4 m² of 12
    raised = [2.0, 0.0, 0.75, 4.0, 2.0, 1.5, 0.0]  # and half a height up: 3 m³ of 21
    turned = [0.0, 0.0, 0.0, 2.0, 4.0, 1.5, np.pi / 2]  # the same box, described turned
    bev, iou3d = box_ious(np.array([shifted, raised, turned]), np.array([CAR]))
    np.testing.assert_allclose(bev[:, 0], [1 / 3, 1 / 3, 1.0], atol=1e-5)
    np.testing.assert_allclose(iou3d[:, 0], [1 / 3, 1 / 7, 1.0], atol=1e-5)
    empty_bev, empty_3d = box_ious(np.zeros((0, 7)), np.array([CAR]))
    assert empty_bev.shape == empty_3d.shape == (0, 1)


def test_average_precision_by_hand():
    # TP, FP, TP over 2 referents: precision 1, 1/2, 2/3 at recall 1/2, 1/2, 1
    scores, tp = np.array([0.9, 0.8, 0.7]), np.array([True, False, True])
    assert average_precision(scores, tp, 2, 40) == pytest.approx((20 * 1 + 20 * 2 / 3) / 40)
    assert average_precision(scores, tp, 2, 11) == pytest.approx((6 * 1 + 5 * 2 / 3) / 11)
    # order is by score, not by position
    assert average_precision(scores[::-1], tp[::-1], 2, 40) == pytest.approx(
        (20 * 1 + 20 * 2 / 3) / 40
    )
    # tied scores are one point whatever their order: 1 TP of 2 detections, 2 referents
    for tied in (np.array([True, False]), np.array([False, True])):
        assert average_precision(np.array([0.5, 0.5]), tied, 2, 40) == pytest.approx(0.5 * 0.5)
    assert average_precision(np.zeros(0), np.zeros(0, dtype=bool), 3) == 0.0
    with pytest.raises(ValueError, match='recall_points'):
        average_precision(scores, tp, 2, 20)


def test_matching_thresholds_and_duplicates():
    # one car referent, IoU 0.6: AP_A's 0.5 is met, AP_B's 0.7 is not
    vehicle = DEFAULT_IOU_THRESHOLDS['A']['vehicle'], DEFAULT_IOU_THRESHOLDS['B']['vehicle']
    ious = [np.array([[0.6], [0.6]])]  # two predictions on it: the second is a duplicate
    for thr, hit in zip(vehicle, (True, False), strict=True):
        s, tp, n = match_commands([np.array([0.4, 0.9])], ious, [np.array([thr])])
        assert n == 1 and tp.tolist() == [False, hit]  # the better-scored one matched
    # a pedestrian with IoU 0.3: 'other' thresholds 0.25 (A) and 0.5 (B)
    other = DEFAULT_IOU_THRESHOLDS['A']['other'], DEFAULT_IOU_THRESHOLDS['B']['other']
    assert [
        match_commands([np.ones(1)], [np.array([[0.3]])], [np.array([t])])[1][0] for t in other
    ] == [
        True,
        False,
    ]
    hits, total = top1_hits(
        [np.array([0.9, 0.1]), np.zeros(0), np.zeros(1)],
        [np.array([[0.2], [0.9]]), np.zeros((0, 1)), np.zeros((1, 0))],
        [np.array([0.5]), np.array([0.5]), np.zeros(0)],
    )
    assert (hits, total) == (0, 2)  # the best box misses; no box; no referent: not counted


def test_groups():
    assert iou_group('vehicle.car') == iou_group('vehicle.bus.bendy') == 'vehicle'
    assert iou_group('vehicle.bicycle') == iou_group('human.pedestrian.adult') == 'other'
    assert iou_group('animal') == iou_group('movable_object.debris') == 'other'


def test_metric_on_exact_and_on_outranked_referents(talk2car_infos):
    ann_file = talk2car_infos['val']
    infos = pickle.load(open(ann_file, 'rb'))['data_list']
    referents = [referent_boxes(info)[0] for info in infos]
    n = len(referents)
    # the referent itself, with any label: 100 everywhere (matching is class-agnostic)
    exact = run_metric(ann_file, [predictions(r, [0.5], [7]) for r in referents])
    for key in ('BEV_AP_A', 'BEV_AP_B', '3D_AP_A', '3D_AP_B', 'BEV_Acc_B', '3D_Acc_A'):
        assert exact[key] == pytest.approx(100.0)
    assert exact['num_commands'] == n
    # a far false positive scored above every referent: the first n detections are all false,
    # then precision rises to 1/2 at full recall, the envelope is 1/2 at every recall: AP 50;
    # the best-scored box of every command misses: accuracy 0
    far = [[60.0, 60.0, 0.0, 4.0, 2.0, 1.5, 0.0]]
    outranked = run_metric(
        ann_file, [predictions(np.concatenate([far, r]), [0.9, 0.5]) for r in referents]
    )
    assert outranked['3D_AP_A'] == pytest.approx(50.0) and outranked['BEV_AP_B'] == pytest.approx(
        50.0
    )
    assert outranked['3D_Acc_A'] == 0.0
    # nothing predicted: 0
    nothing = run_metric(ann_file, [predictions(np.zeros((0, 7)), []) for _ in referents])
    assert nothing['BEV_AP_A'] == 0.0 and nothing['BEV_Acc_A'] == 0.0


def test_metric_between_the_thresholds(talk2car_infos):
    """Boxes grown around the referent to IoU 0.4 (l and w times sqrt(2.5)): AP_A counts the
    referents of the 'other' group (threshold 0.25), not the vehicles (0.5); AP_B none."""
    ann_file = talk2car_infos['val']
    infos = pickle.load(open(ann_file, 'rb'))['data_list']
    preds, others = [], 0
    for info in infos:
        box, (category,) = referent_boxes(info)
        grown = box.copy()
        grown[0, 3:5] *= np.sqrt(2.5)
        preds.append(predictions(grown, [0.5]))
        others += iou_group(category) == 'other'
    assert 0 < others < len(infos)
    result = run_metric(ann_file, preds)
    for kind in ('BEV', '3D'):
        assert result[f'{kind}_Acc_A'] == pytest.approx(100.0 * others / len(infos))
        assert result[f'{kind}_Acc_B'] == 0.0 and result[f'{kind}_AP_B'] == 0.0
        # all scores tie: one point, recall = precision = others / n, held up to that recall
        share = others / len(infos)
        ap = 100.0 * np.floor(40 * share + 1e-9) / 40 * share
        assert result[f'{kind}_AP_A'] == pytest.approx(ap)
    lenient = run_metric(ann_file, preds, iou_thresholds=dict(X=dict(vehicle=0.35, other=0.35)))
    assert lenient['BEV_Acc_X'] == lenient['3D_AP_X'] == pytest.approx(100.0)


def test_bad_input(talk2car_infos, tmp_path):
    with pytest.raises(ValueError, match='has a referred object .test commands carry none'):
        run_metric(talk2car_infos['test'], [predictions(np.zeros((0, 7)), [])])
    with pytest.raises(
        ValueError, match='predictions for sample_idx 99, which the info file does not contain'
    ):
        metric = Talk2CarMetric(ann_file=talk2car_infos['val'])
        metric.process({}, [dict(sample_idx=99, pred_instances_3d=predictions([CAR], [1.0]))])
        metric.compute_metrics(metric.results)
    foreign = tmp_path / 'talk2radar_infos_val.pkl'
    foreign.write_bytes(pickle.dumps(dict(metainfo=dict(dataset='Talk2Radar'), data_list=[])))
    with pytest.raises(ValueError, match="evaluates 'Talk2Car' info files"):
        run_metric(str(foreign), [])
    with pytest.raises(ValueError, match='must give the groups'):
        Talk2CarMetric(ann_file=talk2car_infos['val'], iou_thresholds=dict(A=dict(car=0.5)))
    with pytest.raises(ValueError, match='recall_points'):
        Talk2CarMetric(ann_file=talk2car_infos['val'], recall_points=101)
    unset = Talk2CarMetric()
    with pytest.raises(ValueError, match='no ann_file'):
        _ = unset.ann_file
    unset.dataset_meta = dict(ann_file=talk2car_infos['val'])
    assert unset.ann_file == talk2car_infos['val']
    other = Talk2CarMetric(ann_file=talk2car_infos['train'])
    other.dataset_meta = dict(ann_file=talk2car_infos['val'])
    with pytest.raises(ValueError, match='is not the info file of the dataset evaluated'):
        _ = other.ann_file
