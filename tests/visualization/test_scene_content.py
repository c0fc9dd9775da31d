"""One :class:`Scene` says what a picture draws: its legend lists only that, ground truth keeps
its texts whatever ``label_top_k`` says, other objects are drawn apart, and no text is cut at
the edge of the picture."""

import numpy as np
import pytest
import torch
from mmdet3d.structures import Det3DDataSample, LiDARInstance3DBoxes
from mmengine.structures import InstanceData

from t2r_plugin.visualization import Scene, render_bev, render_scene, scene_figure
from t2r_plugin.visualization.bev import DEFAULT_RANGE
from t2r_plugin.visualization.boxes import GT_COLOUR, OTHER_COLOUR, PRED_COLOUR

CAR = [20.0, 0.0, -1.0, 4.0, 1.8, 1.5, 0.0]


def radar_points(n=200, seed=0):
    rng = np.random.default_rng(seed)
    pts = np.zeros((n, 7), np.float32)
    pts[:, 0] = rng.uniform(1, 50, n)
    pts[:, 1] = rng.uniform(-25, 25, n)
    pts[:, 5] = rng.normal(0, 3, n)
    return pts


def legend(fig):
    return [t.get_text() for t in fig.t2r_axes['bev'].get_legend().get_texts()]


def texts_by_colour(ax, colour):
    from matplotlib.colors import to_hex

    return [t.get_text() for t in ax._t2r_labels if to_hex(t.get_color()) == colour]


def test_scene_checks_its_fields():
    with pytest.raises(ValueError, match=r'points'):
        Scene(np.zeros((5, 2)))
    with pytest.raises(ValueError, match='gt_labels: 2 values for 1 gt_boxes'):
        Scene(radar_points(), gt_boxes=[CAR], gt_labels=[2, 1])
    with pytest.raises(ValueError, match='pred_scores: 1 values for 0 pred_boxes'):
        Scene(radar_points(), pred_scores=[0.5])
    with pytest.raises(ValueError, match='calibration'):
        Scene(radar_points(), image=np.zeros((10, 10, 3), np.uint8))
    scene = Scene(radar_points(), None, gt_boxes=[CAR], gt_labels=[2])
    assert scene.prompt == '' and isinstance(scene.gt_boxes, LiDARInstance3DBoxes)
    with pytest.raises(TypeError, match='not both'):
        render_scene(scene, gt_boxes=[CAR])


def test_a_scene_and_its_fields_given_one_by_one_draw_the_same_picture():
    fields = dict(
        gt_boxes=[CAR], gt_labels=[2], pred_boxes=[CAR], pred_scores=[0.7], pred_labels=[2]
    )
    scene = Scene(radar_points(), 'the car ahead', **fields)
    np.testing.assert_array_equal(
        render_scene(scene), render_scene(radar_points(), 'the car ahead', **fields)
    )
    np.testing.assert_array_equal(
        render_bev(scene), render_bev(radar_points(), 'the car ahead', **fields)
    )


def test_the_legend_lists_only_what_is_drawn():
    points = radar_points()
    only_pred = scene_figure(Scene(points, 'p', pred_boxes=[CAR], pred_scores=[0.5]))
    assert legend(only_pred) == ['prediction (1)']
    thresholded = scene_figure(
        Scene(points, 'p', pred_boxes=[CAR, CAR], pred_scores=[0.5, 0.2]), score_thr=0.3
    )
    assert legend(thresholded) == ['prediction (1, score >= 0.3)']
    no_gt_there = scene_figure(Scene(points, 'p', gt_boxes=np.zeros((0, 7)), gt_labels=[]))
    assert legend(no_gt_there) == ['ground truth (0)']
    nothing = scene_figure(Scene(points, 'p'))
    assert nothing.t2r_axes['bev'].get_legend() is None

    # mmdet3d's Det3DVisualizationHook passes draw_gt=False unless its config sets draw_gt=True
    sample = Det3DDataSample(metainfo=dict(prompt='the car ahead'))
    sample.eval_ann_info = dict(
        gt_bboxes_3d=LiDARInstance3DBoxes(torch.tensor([CAR])), gt_labels_3d=np.array([2])
    )
    pred = InstanceData()
    pred.bboxes_3d = LiDARInstance3DBoxes(torch.tensor([CAR]))
    pred.scores_3d = torch.tensor([0.9])
    pred.labels_3d = torch.tensor([2])
    sample.pred_instances_3d = pred
    hook_default = Scene.from_data_sample(points, sample, draw_gt=False)
    assert hook_default.gt_boxes is None
    assert legend(scene_figure(hook_default)) == ['prediction (1)']
    with_gt = Scene.from_data_sample(points, sample, draw_gt=True)
    assert legend(scene_figure(with_gt)) == ['ground truth (1)', 'prediction (1)']
    assert with_gt.prompt == 'the car ahead'


def test_ground_truth_is_labelled_apart_from_the_top_k_predictions():
    # five objects far apart and 30 overlapping predictions: label_top_k=1 keeps one
    # prediction text, and every object keeps its class name (01201's lone cyclist)
    gt = [[10.0 + 8 * k, -16.0 + 8 * k, -1.0, 1.8, 0.6, 1.7, 0.0] for k in range(5)]
    rng = np.random.default_rng(0)
    pred = np.tile(CAR, (30, 1))
    pred[:, :2] += rng.normal(0, 0.5, (30, 2))
    scene = Scene(
        radar_points(),
        'the cyclist',
        gt_boxes=gt,
        gt_labels=[1] * 5,
        pred_boxes=pred,
        pred_scores=rng.uniform(0.2, 0.9, 30),
        pred_labels=[2] * 30,
    )
    fig = scene_figure(scene, label_top_k=1)
    ax = fig.t2r_axes['bev']
    assert texts_by_colour(ax, GT_COLOUR) == ['Cyclist'] * 5
    assert len(texts_by_colour(ax, PRED_COLOUR)) == 1
    assert '29 more boxes unlabelled' in legend(fig)


def test_texts_near_the_edge_of_the_picture_stay_whole():
    x0, y0, _, x1, y1, _ = DEFAULT_RANGE
    edges = [
        [20.0, y1 - 0.5, -1.0, 4.0, 1.8, 1.5, 0.0],  # at the left edge
        [30.0, y0 + 0.5, -1.0, 4.0, 1.8, 1.5, 0.0],  # at the right edge
        [x1 - 1.0, 0.0, -1.0, 4.0, 1.8, 1.5, 0.0],  # at the top (far) edge
    ]
    near = [[x0 + 0.5, 5.0, -1.0, 1.0, 1.0, 1.5, 0.0]]  # at the bottom (near) edge
    scene = Scene(
        radar_points(),
        'p',
        gt_boxes=near,
        gt_labels=[0],
        pred_boxes=edges,
        pred_scores=[0.9, 0.8, 0.7],
        pred_labels=[2, 2, 2],
    )
    fig = scene_figure(scene)
    ax = fig.t2r_axes['bev']
    renderer = fig.canvas.get_renderer()
    view = ax.get_window_extent(renderer)
    texts = ax._t2r_labels
    assert sorted(t.get_text() for t in texts) == ['Car 0.70', 'Car 0.80', 'Car 0.90', 'Pedestrian']
    for text in texts:
        box = text.get_window_extent(renderer)
        assert view.x0 - 0.5 <= box.x0 and box.x1 <= view.x1 + 0.5, text.get_text()
        assert view.y0 - 0.5 <= box.y0 and box.y1 <= view.y1 + 0.5, text.get_text()


def test_other_objects_are_drawn_apart_from_the_ground_truth():
    others = [[15.0, 8.0, -1.0, 4.0, 1.8, 1.5, 0.0], [35.0, -8.0, -1.0, 4.0, 1.8, 1.5, 0.0]]
    alone = Scene(radar_points(), 'p', other_boxes=others, other_labels=[2, 2])
    assert legend(scene_figure(alone)) == ['objects of the frame (2)']
    beside = Scene(radar_points(), 'p', gt_boxes=[CAR], gt_labels=[2], other_boxes=others)
    assert legend(scene_figure(beside)) == ['ground truth (1)', 'other objects (2)']
    grey = [int(OTHER_COLOUR[i : i + 2], 16) for i in (1, 3, 5)]
    picture = render_bev(alone).astype(int)
    plain = render_bev(Scene(radar_points(), 'p')).astype(int)
    close = lambda image: (np.abs(image - grey).sum(-1) < 30).sum()  # noqa: E731
    assert close(picture) > close(plain) + 30
