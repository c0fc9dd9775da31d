"""BEV pictures put things where the driver sees them and reach files through mmdet3d's API."""

import numpy as np
import pytest
import torch
from mmdet3d.registry import VISUALIZERS
from mmdet3d.structures import Det3DDataSample, LiDARInstance3DBoxes
from mmengine.registry import DefaultScope
from mmengine.structures import InstanceData

import t2r_plugin  # noqa: F401
from t2r_plugin.visualization.bev import GT_COLOUR, PRED_COLOUR, render_bev


def colour_mask(image: np.ndarray, hex_colour: str, tol: int = 40) -> np.ndarray:
    rgb = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)])
    return np.abs(image.astype(int) - rgb).sum(-1) < tol


def radar_points(n=200, seed=0):
    rng = np.random.default_rng(seed)
    pts = np.zeros((n, 7), np.float32)
    pts[:, 0] = rng.uniform(1, 50, n)
    pts[:, 1] = rng.uniform(-25, 25, n)
    pts[:, 5] = rng.normal(0, 3, n)
    return pts


@pytest.mark.parametrize('y, side', [(12.0, 'left'), (-12.0, 'right')])
def test_box_drawn_on_the_drivers_side(y, side):
    image = render_bev(
        radar_points(),
        'the car on the ' + side,
        gt_boxes=[[20.0, y, -1.0, 4.0, 1.8, 1.5, 0.0]],
        gt_labels=[2],
    )
    rows, cols = np.nonzero(colour_mask(image, GT_COLOUR))
    assert len(cols) > 50
    box_col = np.median(cols)
    centre = image.shape[1] / 2
    assert (box_col < centre) if side == 'left' else (box_col > centre)


def test_predictions_below_score_threshold_are_not_drawn():
    pts = radar_points()
    box = [[20.0, 0.0, -1.0, 4.0, 1.8, 1.5, 0.0]]
    shown = render_bev(pts, 'p', pred_boxes=box, pred_scores=[0.6], pred_labels=[2], score_thr=0.5)
    hidden = render_bev(pts, 'p', pred_boxes=box, pred_scores=[0.4], pred_labels=[2], score_thr=0.5)
    assert colour_mask(shown, PRED_COLOUR).sum() > colour_mask(hidden, PRED_COLOUR).sum() + 50


def test_empty_points_and_lidar_width_render(tmp_path):
    out = tmp_path / 'empty.png'
    image = render_bev(np.zeros((0, 7), np.float32), 'nothing here', out_file=str(out))
    assert image.ndim == 3 and out.stat().st_size > 0
    lidar = np.random.default_rng(0).uniform(0, 20, (100, 4)).astype(np.float32)
    assert render_bev(lidar, 'lidar', colour_dim=5).shape == image.shape


def test_visualizer_registered_and_writes_file(tmp_path):
    # the scope a config sets (earlier tests' runners may leave mmengine's scope current)
    with DefaultScope.overwrite_default_scope('mmdet3d'):
        vis = VISUALIZERS.build(
            dict(type='Talk2RadarVisualizer', name='t2r_bev_test', save_dir=str(tmp_path))
        )
    vis.dataset_meta = dict(classes=('Pedestrian', 'Cyclist', 'Car'))
    sample = Det3DDataSample(metainfo=dict(prompt='the car ahead'))
    pred = InstanceData()
    pred.bboxes_3d = LiDARInstance3DBoxes(torch.tensor([[20.0, 0, -1, 4, 1.8, 1.5, 0]]))
    pred.scores_3d = torch.tensor([0.9])
    pred.labels_3d = torch.tensor([2])
    sample.pred_instances_3d = pred
    out = tmp_path / 'sample.png'
    vis.add_datasample(
        'val sample', dict(points=radar_points()), sample, out_file=str(out), pred_score_thr=0.1
    )
    assert out.stat().st_size > 1000
    with pytest.raises(ValueError, match='points'):
        vis.add_datasample('val sample', {}, sample)


def test_far_off_and_degenerate_boxes_are_left_out():
    # an untrained model's boxes: far outside the picture, huge, or not finite
    boxes = [
        [5e6, -3e6, 0, 4, 2, 1.5, 0],
        [20, 0, -1, 1e5, 1e5, 1.5, 0.3],
        [np.nan, 0, 0, 1, 1, 1, 0],
        [20, 5, -1, 4, 1.8, 1.5, 0],
    ]
    image = render_bev(
        radar_points(), 'p', pred_boxes=boxes, pred_scores=[0.9] * 4, pred_labels=[2] * 4
    )
    assert colour_mask(image, PRED_COLOUR).sum() > 50


def test_visualizer_names_pictures_by_prompt_id_and_draws_the_camera(tmp_path, monkeypatch):
    from PIL import Image

    from t2r_plugin.visualization import visualizer as module

    with DefaultScope.overwrite_default_scope('mmdet3d'):
        vis = VISUALIZERS.build(dict(type='Talk2RadarVisualizer', name='t2r_cam_test'))
    image = tmp_path / '00001.jpg'
    Image.new('RGB', (1936, 1216), (120, 120, 120)).save(image)
    lidar2cam = np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])
    cam2img = np.array([[1000.0, 0, 968, 0], [0, 1000, 608, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    shown = tmp_path / 'shown'
    said = []
    monkeypatch.setattr(module, 'print_log', lambda msg, **kw: said.append(msg))
    # a frame with image_2, one without, and one whose infos name a file that is not there
    for k, img_path in enumerate([str(image), None, str(tmp_path / 'gone.jpg')]):
        sample = Det3DDataSample(
            metainfo=dict(prompt=f'prompt {k}', prompt_id=f'00001_{k}', img_path=img_path,
                          lidar2cam=lidar2cam, cam2img=cam2img)
        )  # fmt: skip
        # mmdet3d's hook names the file after the point file: 00001.png for every prompt
        vis.add_datasample('test sample', dict(points=radar_points()), sample,
                           o3d_save_path=str(shown / '00001.png'))  # fmt: skip
    assert sorted(p.name for p in shown.iterdir()) == ['00001_0.png', '00001_1.png', '00001_2.png']
    with Image.open(shown / '00001_0.png') as a, Image.open(shown / '00001_1.png') as b:
        assert a.size[0] > 2 * a.size[1]  # camera view beside the BEV
        assert b.size[0] < 1.2 * b.size[1]  # no image: the BEV alone
    with Image.open(shown / '00001_2.png') as c:
        assert c.size == b.size
    assert len(said) == 1 and 'gone.jpg: image file not found' in said[0]
    said.clear()
    monkeypatch.delenv('DISPLAY', raising=False)
    monkeypatch.delenv('WAYLAND_DISPLAY', raising=False)
    for _ in range(3):  # --show on a machine without a display: one line, no window, no crash
        vis.add_datasample('test sample', dict(points=radar_points()), sample, show=True)
    assert len(said) == 1 and 'no display' in said[0] and '--show-dir DIR' in said[0]


def test_validation_pictures_go_to_the_backends_by_prompt_id(tmp_path):
    # Det3DVisualizationHook.after_val_iter passes no file: the picture goes to the backends
    with DefaultScope.overwrite_default_scope('mmdet3d'):
        vis = VISUALIZERS.build(
            dict(
                type='Talk2RadarVisualizer',
                name='t2r_val_test',
                vis_backends=[dict(type='LocalVisBackend')],
                save_dir=str(tmp_path),
            )
        )
    sample = Det3DDataSample(metainfo=dict(prompt='the car ahead', prompt_id='00042_1'))
    vis.add_datasample('val sample', dict(points=radar_points()), sample, step=7)
    written = [p.name for p in tmp_path.glob('**/vis_image/*.png')]
    assert written == ['00042_1_7.png']
