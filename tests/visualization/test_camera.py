"""The camera view puts points and boxes where the calibration says, and never draws what is
behind the camera or off the image."""

import numpy as np
import pytest
from mmdet3d.structures import LiDARInstance3DBoxes

from t2r_plugin.io.geometry import NEAR_PLANE, project_segments
from t2r_plugin.visualization.bev import GT_COLOUR
from t2r_plugin.visualization.camera import (
    BOX_EDGES,
    FRONT_DIAGONALS,
    box_segments_in_image,
    clip_segments_to_image,
    project_points_to_image,
)
from t2r_plugin.visualization.scene import render_scene, scene_figure

#: Sensor x forward, y left, z up -> camera x right, y down, z forward (no offset).
LIDAR2CAM = np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])
F, CX, CY = 1000.0, 960.0, 600.0
CAM2IMG = np.array([[F, 0, CX, 0], [0, F, CY, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
SHAPE = (1216, 1936)


def pixel(x, y, z):
    """The pinhole projection of a sensor point under the calibration above, by hand."""
    return np.array([CX + F * (-y) / x, CY + F * (-z) / x])


def test_points_land_on_their_pixels_and_the_rest_is_left_out():
    points = np.array(
        [
            [10.0, 0.0, 0.0],  # image centre
            [10.0, 2.0, 1.0],  # left and up
            [20.0, -3.0, -0.5],  # right and down
            [-5.0, 0.0, 0.0],  # behind the camera: would project to the centre again
            [10.0, 20.0, 0.0],  # in front, but left of the image
            [1e-4, 0.0, 0.0],  # closer than the near plane
        ]
    )
    uv, depth, index = project_points_to_image(points, LIDAR2CAM, CAM2IMG, SHAPE)
    assert index.tolist() == [0, 1, 2]
    np.testing.assert_allclose(uv, [pixel(*p) for p in points[:3]], atol=1e-9)
    np.testing.assert_allclose(depth, [10.0, 10.0, 20.0])


def test_box_edges_end_at_the_projected_corners():
    box = LiDARInstance3DBoxes(np.array([[12.0, 1.0, -1.0, 4.0, 2.0, 1.5, 0.3]], np.float32))
    segments, visible = box_segments_in_image(box, LIDAR2CAM, CAM2IMG, SHAPE)
    assert visible.all() and segments.shape == (1, 14, 2, 2)
    corners = box.corners[0].numpy()
    pairs = np.concatenate([BOX_EDGES, FRONT_DIAGONALS])
    for (a, b), (uv_a, uv_b) in zip(pairs, segments[0], strict=True):
        np.testing.assert_allclose(uv_a, pixel(*corners[a]), atol=1e-3)
        np.testing.assert_allclose(uv_b, pixel(*corners[b]), atol=1e-3)
    # 12 edges: every corner on 3 of them; the diagonals join opposite corners of the front face
    assert np.bincount(BOX_EDGES.ravel(), minlength=8).tolist() == [3] * 8
    front = corners[FRONT_DIAGONALS.ravel()]
    heading = np.array([np.cos(0.3), np.sin(0.3)])
    assert ((front[:, :2] - [12.0, 1.0]) @ heading > 1.9).all()  # l / 2 = 2 m ahead


def test_an_edge_reaching_behind_the_camera_is_cut_not_mirrored():
    # an edge along x at y = 1 m (left), z = 0: from 1.5 m behind to 2.5 m ahead of the camera
    start = LIDAR2CAM[:3, :3] @ np.array([-1.5, 1.0, 0.0])
    end = LIDAR2CAM[:3, :3] @ np.array([2.5, 1.0, 0.0])
    uv_a, uv_b, visible = project_segments(start[None], end[None], CAM2IMG)
    assert visible[0]
    np.testing.assert_allclose(uv_b[0], pixel(2.5, 1.0, 0.0))
    # the behind end is replaced by the crossing of the near plane, on the same (left) side
    np.testing.assert_allclose(uv_a[0], pixel(NEAR_PLANE, 1.0, 0.0))
    assert uv_a[0, 0] < uv_b[0, 0] < CX
    # projected naively, the behind end would land mirrored on the right of the centre
    assert pixel(-1.5, 1.0, 0.0)[0] > CX

    a, b, inside = clip_segments_to_image(uv_a, uv_b, SHAPE)
    assert inside[0]
    np.testing.assert_allclose(a[0], [-0.5, CY])  # cut at the left border
    np.testing.assert_allclose(b[0], uv_b[0])


def test_boxes_behind_or_beside_the_camera_draw_nothing_and_straddling_ones_stay_in_the_image():
    boxes = LiDARInstance3DBoxes(
        np.array(
            [
                [-10.0, 0.0, -1.0, 4.0, 2.0, 1.5, 0.0],  # behind
                [0.5, 6.0, -1.0, 4.0, 2.0, 1.5, 0.0],  # beside the ego car, reaching behind
                [10.0, 0.0, -1.0, 4.0, 2.0, 1.5, 0.0],  # ahead
            ],
            np.float32,
        )
    )
    segments, visible = box_segments_in_image(boxes, LIDAR2CAM, CAM2IMG, SHAPE)
    assert not visible[0].any()
    assert visible[2].all()
    drawn = segments[visible]
    assert np.isfinite(drawn).all()
    assert (drawn[..., 0] >= -0.5 - 1e-9).all() and (drawn[..., 0] <= SHAPE[1] - 0.5 + 1e-9).all()
    assert (drawn[..., 1] >= -0.5 - 1e-9).all() and (drawn[..., 1] <= SHAPE[0] - 0.5 + 1e-9).all()
    assert np.isnan(segments[~visible]).all()


def test_clipping_to_the_image_border():
    a, b, inside = clip_segments_to_image(
        np.array([[-100.0, 100.0], [50.0, 50.0], [-10.0, -10.0], [-20.0, 10.0], [np.nan, 0]]),
        np.array([[3000.0, 100.0], [60.0, 70.0], [-5.0, 3000.0], [-20.0, 500.0], [1.0, 1.0]]),
        SHAPE,
    )
    assert inside.tolist() == [True, True, False, False, False]
    np.testing.assert_allclose(a[0], [-0.5, 100.0])
    np.testing.assert_allclose(b[0], [SHAPE[1] - 0.5, 100.0])
    np.testing.assert_allclose([a[1], b[1]], [[50.0, 50.0], [60.0, 70.0]])


def radar_points(n=300, seed=0):
    rng = np.random.default_rng(seed)
    pts = np.zeros((n, 7), np.float32)
    pts[:, 0] = rng.uniform(2, 50, n)
    pts[:, 1] = rng.uniform(-20, 20, n)
    pts[:, 5] = rng.normal(0, 3, n)
    return pts


def test_camera_view_beside_the_bev_and_the_fallback_without_image():
    image = np.full((*SHAPE, 3), 128, np.uint8)
    box = [[15.0, 3.0, -1.0, 4.0, 1.8, 1.6, 0.0]]
    fig = scene_figure(
        radar_points(),
        'the car on the left',
        gt_boxes=box,
        gt_labels=[2],
        image=image,
        lidar2cam=LIDAR2CAM,
        cam2img=CAM2IMG,
    )
    assert set(fig.t2r_axes) == {'camera', 'bev'}
    fig.canvas.draw()
    picture = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    # the green box is drawn around the pixel its centre projects to (in figure pixels)
    ax = fig.t2r_axes['camera']
    centre = ax.transData.transform(pixel(15.0, 3.0, -0.2))
    green = [int(GT_COLOUR[i : i + 2], 16) for i in (1, 3, 5)]
    rows, cols = np.nonzero(np.abs(picture - green).sum(-1) < 40)
    height = picture.shape[0]
    in_camera = cols < ax.get_window_extent().x1
    assert in_camera.sum() > 30
    assert abs(np.median(cols[in_camera]) - centre[0]) < 15
    assert abs(np.median(height - rows[in_camera]) - centre[1]) < 15

    bev_only = render_scene(radar_points(), 'p', gt_boxes=box, gt_labels=[2])
    with_camera = render_scene(
        radar_points(), 'p', gt_boxes=box, image=image, lidar2cam=LIDAR2CAM, cam2img=CAM2IMG
    )
    assert with_camera.shape[1] > 1.8 * bev_only.shape[1]
    assert set(scene_figure(radar_points(), 'p').t2r_axes) == {'bev'}
    with pytest.raises(ValueError, match='calibration'):
        render_scene(radar_points(), 'p', image=image)


def test_many_boxes_keep_their_texts_legible():
    rng = np.random.default_rng(1)
    boxes = np.tile([20.0, 0.0, -1.0, 4.0, 1.8, 1.6, 0.0], (40, 1))
    boxes[:, :2] += rng.normal(0, 0.5, (40, 2))
    scores = rng.uniform(0.1, 0.9, 40)
    fig = scene_figure(
        radar_points(),
        'the cars ahead',
        pred_boxes=boxes,
        pred_scores=scores,
        pred_labels=[2] * 40,
        image=np.zeros((*SHAPE, 3), np.uint8),
        lidar2cam=LIDAR2CAM,
        cam2img=CAM2IMG,
        label_top_k=5,
    )
    renderer = fig.canvas.get_renderer()
    best = sorted(scores)[::-1][:5]
    for ax in fig.t2r_axes.values():
        texts = list(ax._t2r_labels)
        assert 1 <= len(texts) <= 5
        assert {t.get_text() for t in texts} <= {f'Car {s:.2f}' for s in best}
        extents = [t.get_window_extent(renderer) for t in texts]
        for i, a in enumerate(extents):
            assert not any(a.overlaps(b) for b in extents[i + 1 :])
    legend = [t.get_text() for t in fig.t2r_axes['bev'].get_legend().get_texts()]
    assert '35 more boxes unlabelled' in legend
