"""Behaviour of the VoD evaluation on hand-built cases (plain arrays in, figures out)."""

import numpy as np
import pytest

from t2r_plugin.evaluation.functional.vod_eval import (
    DRIVING_CORRIDOR,
    ENTIRE_AREA,
    VoDEvaluator,
    depth_bin_area,
    evaluate_annotations,
    format_table,
)


def obj(
    name='Car',
    x=0.0,
    z=10.0,
    ry=0.3,
    score=0.0,
    height=100.0,
    occ=0,
    alpha=None,
    dims=None,
    u=500.0,
):
    dims = dims or {
        'Car': (4.0, 1.5, 1.8),
        'Pedestrian': (0.6, 1.7, 0.6),
        'Cyclist': (1.8, 1.7, 0.6),
    }.get(name, (4.0, 1.5, 1.8))
    return dict(
        name=name,
        truncated=0.0,
        occluded=occ,
        alpha=ry - np.arctan2(x, z) if alpha is None else alpha,
        bbox=[u, 300.0, u + 80.0, 300.0 + height],
        dimensions=list(dims),
        location=[x, 1.6, z],
        rotation_y=ry,
        score=score,
    )


def anno(objs):
    keys = ('truncated', 'occluded', 'alpha', 'rotation_y', 'score')
    out = {k: np.array([o[k] for o in objs], dtype=float).reshape(-1) for k in keys}
    out['occluded'] = out['occluded'].astype(int)
    out['name'] = np.array([o['name'] for o in objs], dtype='<U32')
    out['bbox'] = np.array([o['bbox'] for o in objs], dtype=float).reshape(-1, 4)
    out['dimensions'] = np.array([o['dimensions'] for o in objs], dtype=float).reshape(-1, 3)
    out['location'] = np.array([o['location'] for o in objs], dtype=float).reshape(-1, 3)
    return out


def cars_scene(n=60, x=0.0, **kw):
    """``n`` cars 6 m apart along z, one per frame pair, with perfect detections."""
    gts, dts = [], []
    for i in range(n):
        g = [obj(x=x, z=5.0 + (i % 4) * 5.0, u=100.0 + 40 * (i % 4), **kw)]
        d = [dict(o, score=0.3 + 0.01 * i) for o in g]
        gts.append(g)
        dts.append(d)
    return gts, dts


def evaluate(gts, dts, **kw):
    return evaluate_annotations([anno(g) for g in gts], [anno(d) for d in dts], **kw)


def test_perfect_detections_give_100_everywhere():
    res = evaluate(*cars_scene())
    for area in ('EAA', 'DCA'):
        for fig in ('3d_R11', 'bev_R11', 'aos_R11', '3d_R40', 'bev_R40', 'aos_R40'):
            assert res[f'{area}/Car_{fig}'] == pytest.approx(100.0)
        assert res[f'{area}/Car_num_gt'] == 60
        assert res[f'{area}/Pedestrian_3d_R11'] == 0.0  # no pedestrians at all
    assert res['EAA/mAP_3d_R11'] == pytest.approx(100.0 / 3)


def test_single_ground_truth_fills_one_recall_point():
    """The devkit samples precision at true-positive scores, one recall level (of 41) per true
    positive: one object fills one point, perfect detection scores 100 only from 40 objects."""
    res = evaluate([[obj()]], [[obj(score=0.9)]])
    assert res['EAA/Car_3d_R11'] == pytest.approx(100.0 / 11)
    assert res['EAA/Car_3d_R40'] == 0.0


def test_flipped_orientation_only_costs_aos():
    gts, dts = cars_scene()
    dts = [[dict(o, alpha=o['alpha'] + np.pi) for o in d] for d in dts]
    res = evaluate(gts, dts)
    assert res['EAA/Car_3d_R11'] == pytest.approx(100.0)
    assert res['EAA/Car_aos_R11'] == pytest.approx(0.0, abs=1e-9)


def test_false_positives_lower_precision_but_neighbours_and_small_boxes_do_not():
    gts, dts = cars_scene()
    base = evaluate(gts, dts)['EAA/Car_3d_R11']
    # a confident Car detection on a Van (neighbour class) is neither TP nor FP
    with_van = [g + [obj('Van', x=-8.0, z=12.0, u=1200.0)] for g in gts]
    van_dets = [d + [obj('Car', x=-8.0, z=12.0, u=1200.0, score=0.99)] for d in dts]
    assert evaluate(with_van, van_dets)['EAA/Car_3d_R11'] == pytest.approx(base)
    # the same detection with nothing under it is a false positive in every frame
    fps = [d + [obj('Car', x=-8.0, z=12.0, u=1200.0, score=0.99)] for d in dts]
    assert evaluate(gts, fps)['EAA/Car_3d_R11'] < base - 10
    # ... unless its image box is under 40 px: then it is ignored
    small = [d + [obj('Car', x=-8.0, z=12.0, u=1200.0, score=0.99, height=39.0)] for d in dts]
    assert evaluate(gts, small)['EAA/Car_3d_R11'] == pytest.approx(base)


def test_small_or_occluded_ground_truth_is_not_counted():
    gts, dts = cars_scene(n=120)
    gts = [[dict(o, height=40.0 if i % 2 else 100.0) for o in g] for i, g in enumerate(gts)]
    gts = [
        [dict(o, bbox=[o['bbox'][0], 300.0, o['bbox'][2], 300.0 + o['height']]) for o in g]
        for g in gts
    ]
    gts[0][0]['occluded'] = 5
    res = evaluate(gts, dts)
    assert res['EAA/Car_num_gt'] == 59  # 60 tall ones minus the occluded one
    assert res['EAA/Car_3d_R11'] == pytest.approx(100.0)  # their detections are not FPs


def test_driving_corridor_keeps_lateral_4m_and_25m_depth():
    gts, dts = cars_scene(n=60, x=0.0)
    wide, wide_dt = cars_scene(n=60, x=6.0)
    far = [[obj(x=0.0, z=30.0)] for _ in range(30)]
    res = evaluate(gts + wide + far, dts + wide_dt + [[] for _ in far])
    assert res['EAA/Car_num_gt'] == 150
    assert res['DCA/Car_num_gt'] == 60
    # the missed far cars cost recall only in the entire area
    assert res['DCA/Car_3d_R11'] == pytest.approx(100.0)
    assert res['EAA/Car_3d_R40'] < 100.0


def test_dontcare_region_absorbs_false_positives_for_aos_only():
    gts, dts = cars_scene()
    fp = obj('Car', x=-8.0, z=12.0, u=1200.0, score=0.99)
    dc = dict(
        obj('DontCare', u=1190.0, height=120.0),
        dimensions=[-1, -1, -1],
        location=[-1000, -1000, -1000],
        rotation_y=-10,
        alpha=-10,
    )
    dc['bbox'] = [1190.0, 290.0, 1300.0, 420.0]
    with_fp = [d + [fp] for d in dts]
    plain = evaluate(gts, with_fp)
    covered = evaluate([g + [dc] for g in gts], with_fp)
    assert plain['EAA/Car_aos_R11'] < 60
    assert covered['EAA/Car_aos_R11'] == pytest.approx(100.0)
    assert covered['EAA/Car_3d_R11'] == pytest.approx(plain['EAA/Car_3d_R11'])


def test_frame_subset_equals_evaluating_only_those_frames():
    rng = np.random.default_rng(3)
    gts, dts = [], []
    for _ in range(40):
        g = [
            obj(
                x=float(rng.uniform(-6, 6)),
                z=float(rng.uniform(4, 40)),
                ry=float(rng.uniform(-3, 3)),
                u=float(100 + 200 * k),
            )
            for k in range(3)
        ]
        d = [
            dict(
                o,
                location=[
                    o['location'][0] + rng.normal(0, 0.4),
                    1.6,
                    o['location'][2] + rng.normal(0, 0.4),
                ],
                score=float(rng.random()),
            )
            for o in g
            if rng.random() < 0.8
        ]
        gts.append(g)
        dts.append(d)
    mask = np.arange(40) % 3 == 0
    ev = VoDEvaluator([anno(g) for g in gts], [anno(d) for d in dts])
    sub = ev.evaluate(frames=mask)
    direct = evaluate(
        [g for g, m in zip(gts, mask, strict=True) if m],
        [d for d, m in zip(dts, mask, strict=True) if m],
    )
    assert sub == pytest.approx(direct)
    assert ev.evaluate(frames=np.flatnonzero(mask)) == pytest.approx(direct)


def test_depth_bins_split_boxes_by_camera_depth():
    area = depth_bin_area(10, 20)
    loc = np.array([[0, 0, 9.99], [0, 0, 10.0], [0, 0, 19.99], [0, 0, 20.0]])
    assert area.outside(loc).tolist() == [True, False, False, True]
    assert depth_bin_area(50, None).outside(np.array([[0, 0, 49.0], [0, 0, 80.0]])).tolist() == [
        True,
        False,
    ]
    assert area.key == 'depth_10-20m' and depth_bin_area(50, None).key == 'depth_50+m'
    gts, dts = cars_scene(n=120)  # cars at z = 5, 10, 15, 20
    res = evaluate(gts, dts, areas=[area], metrics=('3d',))
    assert res['depth_10-20m/Car_num_gt'] == 60
    assert res['depth_10-20m/Car_3d_R11'] == pytest.approx(100.0)
    assert 'depth_10-20m/Car_bev_R11' not in res


def test_no_detections_and_no_frames_with_objects():
    gts, _ = cars_scene()
    res = evaluate(gts, [[] for _ in gts])
    assert res['EAA/Car_3d_R11'] == 0.0 and res['DCA/mAOS_R40'] == 0.0
    res = evaluate([[] for _ in range(5)], [[obj(score=0.5)] for _ in range(5)])
    assert res['EAA/Car_3d_R11'] == 0.0 and res['EAA/Car_num_gt'] == 0


def test_format_table_lists_both_areas():
    res = evaluate(*cars_scene())
    table = format_table(res)
    assert ENTIRE_AREA.title in table and DRIVING_CORRIDOR.title in table
    assert '100.00' in table and 'Cyclist' in table


def test_misaligned_inputs_are_rejected():
    with pytest.raises(ValueError, match='frames'):
        evaluate_annotations([anno([obj()])], [])
    bad = anno([obj()])
    bad['bbox'] = bad['bbox'][:, :3]
    with pytest.raises(ValueError, match='bbox'):
        evaluate_annotations([bad], [anno([])])
    nan = anno([obj(), obj(score=float('nan'))])
    with pytest.raises(ValueError, match='detections frame 1: score has NaN'):
        evaluate_annotations([anno([]), anno([])], [anno([]), nan])
