"""A multi-sensor scene draws both clouds apart: radar by compensated radial velocity on a
diverging scale with a colour bar, LiDAR as small dots of one neutral grey, in the BEV, the
camera view and the interactive page."""

from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

from t2r_plugin.visualization import Scene, scene_figure, scene_page
from t2r_plugin.visualization.bev import LIDAR_COLOUR

#: Sensor x forward, y left, z up -> camera x right, y down, z forward (no offset).
LIDAR2CAM = np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])
F, CX, CY = 1000.0, 960.0, 600.0
CAM2IMG = np.array([[F, 0, CX, 0], [0, F, CY, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
SHAPE = (1216, 1936)
RECEDING, APPROACHING, LIDAR_AT = (20.0, 8.0), (30.0, -8.0), (12.0, 1.5)


def rgb(colour):
    return np.array(matplotlib.colors.to_rgb(colour)) * 255


def two_clouds(seed=0):
    rng = np.random.default_rng(seed)
    radar = np.zeros((80, 7), np.float32)
    for rows, (x, y), v in ((slice(0, 40), RECEDING, 6.0), (slice(40, 80), APPROACHING, -6.0)):
        radar[rows, 0] = x + rng.uniform(-0.6, 0.6, 40)
        radar[rows, 1] = y + rng.uniform(-0.6, 0.6, 40)
        radar[rows, 2] = rng.uniform(-0.5, 0.5, 40)
        radar[rows, 5] = v
    lidar = np.zeros((3000, 4), np.float32)
    lidar[:, 0] = LIDAR_AT[0] + rng.uniform(-1.5, 1.5, 3000)
    lidar[:, 1] = LIDAR_AT[1] + rng.uniform(-1.5, 1.5, 3000)
    lidar[:, 2] = rng.uniform(-0.8, 0.8, 3000)
    return radar, lidar


def count_near(picture, ax, where, colour, radius=12, tol=30):
    """Pixels of ``colour`` within ``radius`` px of data point ``where`` of ``ax``."""
    col, row_up = ax.transData.transform(where)
    row = picture.shape[0] - row_up
    r0, r1 = int(row - radius), int(row + radius)
    c0, c1 = int(col - radius), int(col + radius)
    patch = picture[max(r0, 0) : r1, max(c0, 0) : c1].astype(float)
    return int((np.abs(patch - rgb(colour)).sum(-1) < tol).sum())


def draw(scene):
    fig = scene_figure(scene)
    fig.canvas.draw()
    return fig, np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def test_bev_and_camera_draw_radar_by_velocity_and_lidar_in_grey():
    radar, lidar = two_clouds()
    image = np.full((*SHAPE, 3), 255, np.uint8)
    scene = Scene(radar, 'the car', image=image, lidar2cam=LIDAR2CAM, cam2img=CAM2IMG,
                  lidar_points=lidar)  # fmt: skip
    fig, picture = draw(scene)
    cmap = matplotlib.colormaps['coolwarm']
    red, blue = cmap(1.0)[:3], cmap(0.0)[:3]
    bev, cam = fig.t2r_axes['bev'], fig.t2r_axes['camera']

    def bev_xy(x, y):  # the BEV draws sensor y leftwards, x upwards
        return (-y, x)

    def cam_uv(x, y, z=0.0):
        return (CX + F * (-y) / x, CY + F * (-z) / x)

    for ax, at in ((bev, bev_xy), (cam, cam_uv)):
        grey_at_lidar = count_near(picture, ax, at(*LIDAR_AT), LIDAR_COLOUR)
        assert grey_at_lidar > 20, ax
        assert count_near(picture, ax, at(*LIDAR_AT), red) == 0
        assert count_near(picture, ax, at(*LIDAR_AT), blue) == 0
        assert count_near(picture, ax, at(*RECEDING), red, tol=60) > 10, ax
        assert count_near(picture, ax, at(*APPROACHING), blue, tol=60) > 10, ax
        # (a few edge pixels of the black-rimmed radar markers blend to grey)
        assert count_near(picture, ax, at(*RECEDING), LIDAR_COLOUR) < grey_at_lidar / 10
    legend = [t.get_text() for t in bev.get_legend().get_texts()]
    assert 'LiDAR points (3000)' in legend and 'radar points (80, colour bar)' in legend
    labels = [a.get_ylabel() for a in fig.axes if a not in (bev, cam)]
    assert 'radar v_r compensated (m/s)' in labels  # the colour bar of the radar's scale


def test_a_single_cloud_is_drawn_as_before():
    radar, lidar = two_clouds()
    fig, _ = draw(Scene(radar, 'p'))
    assert fig.t2r_axes['bev'].get_legend() is None  # no cloud names without a second cloud
    assert 'v_r compensated (m/s)' in [a.get_ylabel() for a in fig.axes]
    fig, picture = draw(Scene(radar[:0], 'p', lidar_points=lidar))  # radar absent: LiDAR alone
    assert count_near(picture, fig.t2r_axes['bev'], (-LIDAR_AT[1], LIDAR_AT[0]), LIDAR_COLOUR)


def test_the_page_has_a_grey_lidar_layer_beside_the_radar_scale():
    radar, lidar = two_clouds()
    fig = scene_page(radar, [dict(prompt='p', bboxes_3d=[], scores_3d=[], labels_3d=[])],
                     lidar_points=lidar)  # fmt: skip
    by_name = {t.name: t for t in fig.data}
    lidar_trace = by_name['LiDAR points (3000)']
    assert lidar_trace.marker.color == LIDAR_COLOUR and len(lidar_trace.x) == 3000
    radar_trace = by_name['radar points (80)']
    assert np.array_equal(np.asarray(radar_trace.marker.color), radar[:, 5])
    assert radar_trace.marker.cmin == -6.0 and radar_trace.marker.cmax == 6.0
    assert radar_trace.marker.colorbar.title.text == 'v_r compensated (m/s)'
    without = scene_page(radar, [])
    assert [t.name for t in without.data][0] == 'points (80)'


MULTI_SENSOR = (
    'projects/T-RadarNet/configs/multi_sensor/'
    't-radarnet_pillar016_second_dfpn_ggf_{}_4xb4-cosine-80e_talk2radar-lidar-radar5.py'
)


@pytest.mark.parametrize('kind', ['text-routed', 'concat', 'early-fusion'])
def test_validation_pictures_of_a_multi_sensor_sample_draw_both_clouds(
    kind, release_root, tmp_path
):
    """Every shipped multi-sensor config packs each sample's ``sensors``: mmdet3d's own
    ``Det3DVisualizationHook``, which reads only the sample's point file (the reference's, the
    LiDAR), then draws every cloud: the LiDAR grey, the radar by velocity."""
    from mmdet3d.engine.hooks import Det3DVisualizationHook
    from mmdet3d.registry import DATASETS, VISUALIZERS
    from mmengine.registry import DefaultScope
    from PIL import Image

    from t2r_plugin.datasets.multi_sensor_converter import create_multi_sensor_info_files
    from t2r_plugin.testing import load_config
    from tests import REPO

    written = create_multi_sensor_info_files(
        release_root.root, ['radar_5frames', 'lidar'], str(tmp_path / 'infos'), log=lambda m: None
    )
    cfg = load_config(REPO / MULTI_SENSOR.format(kind))
    with DefaultScope.overwrite_default_scope('mmdet3d'):
        dataset = DATASETS.build(
            dict(cfg.test_dataloader.dataset, data_root=release_root.root, ann_file=written['val'])
        )
        vis = VISUALIZERS.build(
            dict(
                cfg.visualizer,
                name=f't2r_two_clouds_{kind}',
                vis_backends=[dict(type='LocalVisBackend')],
                save_dir=str(tmp_path / 'vis'),
            )
        )
    vis.dataset_meta = dict(classes=('Pedestrian', 'Cyclist', 'Car'))
    hook = Det3DVisualizationHook(draw=True, interval=1, vis_task='lidar_det')
    hook._visualizer = vis  # the instance the runner would have made current
    sample = dataset[0]['data_samples']
    assert set(sample.metainfo['sensors']) == {'radar_5frames', 'lidar'}
    assert sample.lidar_path.endswith('.bin') and '/lidar/' in sample.lidar_path

    def picture(sensors, step):
        """What the hook writes for the sample with this ``sensors`` entry (None: without)."""
        meta = {k: v for k, v in sample.metainfo.items() if k != 'sensors'}
        if sensors is not None:
            meta['sensors'] = sensors
        out = type(sample)(metainfo=meta)
        hook.after_val_iter(SimpleNamespace(iter=step), 0, {}, [out])
        (path,) = (tmp_path / 'vis' / 'vis_data' / 'vis_image').glob(f'*_{step}.png')
        with Image.open(path) as img:
            return np.asarray(img.convert('RGB')).astype(float)

    sensors = sample.metainfo['sensors']
    both, one = picture(sensors, 0), picture(None, 1)
    grey = rgb(LIDAR_COLOUR)

    def count(image):
        return int((np.abs(image - grey).sum(-1) < 30).sum())

    assert count(both) > count(one) + 100  # the LiDAR drawn grey beside the radar
    # the radar coloured by its compensated radial velocity: the velocities reversed (the
    # colour scale is symmetric, so it stays) change the picture, nothing else does
    radar = sensors['radar_5frames']
    cloud = np.fromfile(radar['lidar_path'], np.float32).reshape(-1, 7).copy()
    assert np.abs(cloud[:, 5]).max() > 0.5
    cloud[:, 5] *= -1
    reversed_file = tmp_path / 'reversed.bin'
    cloud.tofile(reversed_file)
    reversed_ = picture(dict(sensors, radar_5frames=dict(radar, lidar_path=str(reversed_file))), 2)
    same = picture(dict(sensors), 3)
    assert np.array_equal(same, both)
    assert (np.abs(reversed_ - both).sum(-1) > 60).sum() > 50
