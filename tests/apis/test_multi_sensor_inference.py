"""The inferencer and ``t2r infer`` on a multi-sensor model: a cloud and a calibration per sensor.

The model is the shipped LiDAR + Radar5 text-routed T-RadarNet (offline MiniLM variant) with
initialised weights, its x / y range cropped for speed (every module as shipped); the frames
are the synthetic release's (``release_root``: both sensor folders of the same scenes, each
with its own calibration). What is checked is the plumbing, not the answers: the clouds reach
the model in the frame sensor's (LiDAR) frame exactly as the converted dataset gives them,
every sensor or either alone is answered and reported, and bad input is one clear line.
"""

import json
import os
import warnings

import numpy as np
import pytest

from t2r_plugin.cli import main
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from t2r_plugin.errors import InvalidInputError
from tests import REPO
from tests.datasets.box_geometry import calib_matrix

SHIPPED = (
    'projects/T-RadarNet/configs/multi_sensor/'
    't-radarnet_pillar016_second_dfpn_ggf_minilm_text-routed_4xb4-cosine-80e_talk2radar-lidar-radar5.py'
)
CROP = (0.0, -12.8, 25.6, 12.8)
SENSORS = ('radar_5frames', 'lidar')
PROMPTS = ['the moving car ahead', 'the pedestrian on the left']


@pytest.fixture(scope='module')
def ms_config(tmp_path_factory, release_root) -> str:
    """The shipped config, cropped, on the release converted with ``--sensors`` (a file)."""
    from t2r_plugin.datasets.multi_sensor_converter import create_multi_sensor_info_files
    from t2r_plugin.testing import crop_point_cloud_range, load_config

    tmp = tmp_path_factory.mktemp('ms_infer')
    create_multi_sensor_info_files(
        release_root.root, list(SENSORS), str(tmp / 'infos'), log=lambda m: None
    )
    cfg = load_config(REPO / SHIPPED)
    pcr = crop_point_cloud_range(cfg.model, CROP, fast_test=True)
    cfg.model.data_preprocessor.sensor_voxel_layers.lidar.point_cloud_range = pcr
    cfg.model.sensors.lidar.voxel_encoder.point_cloud_range = pcr
    cfg.model.sensors.lidar.middle_encoder.output_shape = cfg.model.pts_middle_encoder.output_shape
    cfg.model.pts_bbox_head.separate_head.dcn_config.type = 'DCNTorch'
    # a file inheriting the shipped one (Config.dump would sort the sensors by name)
    path = tmp / 'ms.py'
    path.write_text(
        f'_base_ = [{str(REPO / SHIPPED)!r}]\n'
        f'model = dict(_delete_=True, **{cfg.model.to_dict()!r})\n'
        f'test_dataloader = dict(dataset=dict(data_root={release_root.root!r}, '
        f'ann_file={str(tmp / "infos" / "talk2radar_infos_val.pkl")!r}))\n'
    )
    return str(path)


@pytest.fixture(scope='module')
def ms_checkpoint(ms_config, tmp_path_factory) -> str:
    """A checkpoint of that model with initialised weights (seed 0) and its classes."""
    import torch
    from mmdet3d.registry import MODELS
    from mmengine.registry import init_default_scope
    from mmengine.runner import save_checkpoint

    from t2r_plugin.testing import load_config

    init_default_scope('mmdet3d')
    torch.manual_seed(0)
    model = MODELS.build(load_config(ms_config).model)
    model.init_weights()
    path = tmp_path_factory.mktemp('ms_ckpt') / 'ms.pth'
    meta = dict(dataset_meta=dict(classes=('Pedestrian', 'Cyclist', 'Car')))
    save_checkpoint(dict(state_dict=model.state_dict(), meta=meta), str(path))
    return str(path)


@pytest.fixture(scope='module')
def ms_inferencer(ms_config, ms_checkpoint):
    from t2r_plugin.apis import Talk2RadarInferencer

    return Talk2RadarInferencer(ms_config, ms_checkpoint)


@pytest.fixture(scope='module')
def ms_frame(release_root) -> dict:
    """A validation frame of both sensors: ``points`` / ``calib`` as ``{sensor: file}``."""
    fid = release_root.split_ids('val')[0]
    return dict(
        id=fid,
        points={
            s: os.path.join(release_root.frame_dir('velodyne', sensor=s), fid + '.bin')
            for s in SENSORS
        },
        calib={
            s: os.path.join(release_root.frame_dir('calib', sensor=s), fid + '.txt')
            for s in SENSORS
        },
        image=os.path.join(release_root.frame_dir('image_2'), fid + '.jpg'),
    )


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        out = fn(*args, **kwargs)
    return out, [str(w.message) for w in caught]


# ------------------------------------------------------------------------------ Python API


def assert_two_cloud_pictures(show, page, frame):
    """The picture has the camera view beside the BEV and the page counts both clouds."""
    from PIL import Image

    with Image.open(show) as img:
        assert img.size[0] > 2 * img.size[1]  # the camera view beside the BEV
    text = page.read_text(encoding='utf-8')
    lidar = np.fromfile(frame['points']['lidar'], dtype=np.float32).reshape(-1, 4)
    radar = np.fromfile(frame['points']['radar_5frames'], dtype=np.float32).reshape(-1, 7)
    assert f'LiDAR points ({len(lidar)})' in text and f'radar points ({len(radar)})' in text
    return text


def test_clouds_reach_the_model_as_the_converted_dataset_gives_them(ms_inferencer, ms_frame):
    from mmdet3d.registry import DATASETS

    spec = ms_inferencer.sensor_spec
    assert spec.frame_sensor == 'lidar' and spec.sensors == list(SENSORS)
    frame = ms_inferencer.read_frame(ms_frame['points'], ms_frame['calib'])
    # the frame change, computed here from the two calibration files' text
    lidar2ref = np.linalg.inv(calib_matrix(ms_frame['calib']['lidar']))
    lidar2ref = lidar2ref @ calib_matrix(ms_frame['calib']['radar_5frames'])
    raw = np.fromfile(ms_frame['points']['radar_5frames'], dtype=np.float32).reshape(-1, 7)
    want = raw.copy()
    want[:, :3] = raw[:, :3] @ lidar2ref[:3, :3].T + lidar2ref[:3, 3]
    assert np.allclose(frame.clouds['radar_5frames'], want, atol=1e-4)
    assert np.array_equal(frame.clouds['radar_5frames'][:, 3:], raw[:, 3:])  # as measured
    lidar = np.fromfile(ms_frame['points']['lidar'], dtype=np.float32).reshape(-1, 4)
    assert np.array_equal(frame.clouds['lidar'], lidar)  # the frame sensor: unmoved
    # the model input is the test dataset's for this frame (converter, loader, range filter)
    cfg = ms_inferencer.cfg.test_dataloader.dataset
    dataset = DATASETS.build(dict(cfg, indices=None))
    ids = [dataset.get_data_info(i)['frame_id'] for i in range(len(dataset))]
    index = ids.index(ms_frame['id'])
    sample = dataset[index]
    data = ms_inferencer._sensor_frame_data(frame, (1216, 1936))
    assert sorted(data['inputs']) == sorted(sample['inputs']) == ['points', 'points_lidar']
    for key in ('points', 'points_lidar'):
        assert len(sample['inputs'][key]) > 0
        assert np.allclose(data['inputs'][key][0].numpy(), sample['inputs'][key].numpy(), atol=1e-5)


def test_both_sensors_or_either_alone_are_answered_and_reported(ms_inferencer, ms_frame):
    points, calib = ms_frame['points'], ms_frame['calib']
    both, caught = quiet(ms_inferencer, points, PROMPTS, calib=calib)
    assert not [m for m in caught if 'no points of' in m]
    assert [r['sensors_used'] for r in both] == [list(SENSORS)] * 2
    assert all(r['bboxes_3d'] and 'kitti_lines' in r for r in both)  # the LiDAR's camera
    # K prompts at once answer as one at a time
    one, _ = quiet(ms_inferencer, points, PROMPTS[1], calib=calib)
    assert np.allclose(one[0]['bboxes_3d'], both[1]['bboxes_3d'], atol=1e-4)
    radar, caught = quiet(
        ms_inferencer, {'radar_5frames': points['radar_5frames']}, PROMPTS[0], calib=calib
    )
    assert radar[0]['sensors_used'] == ['radar_5frames']
    assert any('no points of lidar' in m and 'sensor dropout' in m for m in caught)
    # the LiDAR alone needs no calibration: it is the frame of the boxes; model names work too
    lidar, caught = quiet(ms_inferencer, {'lidar': points['lidar']}, PROMPTS[0])
    assert lidar[0]['sensors_used'] == ['lidar']
    assert any('no points of radar_5frames' in m for m in caught)
    assert not np.allclose(lidar[0]['scores_3d'][:5], radar[0]['scores_3d'][:5])
    by_name, _ = quiet(ms_inferencer, {'radar': points['radar_5frames']}, PROMPTS[0], calib=calib)
    assert by_name[0]['bboxes_3d'] == radar[0]['bboxes_3d']


def test_a_sensor_without_points_in_range_is_not_a_crash(ms_inferencer, ms_frame):
    radar = np.fromfile(ms_frame['points']['radar_5frames'], dtype=np.float32).reshape(-1, 7)
    lidar = np.fromfile(ms_frame['points']['lidar'], dtype=np.float32).reshape(-1, 4)
    far = radar.copy()
    far[:, 0] += 80.0  # all beyond the model's range once in the LiDAR frame
    points = dict(radar_5frames=far, lidar=lidar)
    out, _ = quiet(ms_inferencer, points, PROMPTS[0], calib=ms_frame['calib'])
    assert out[0]['sensors_used'] == ['lidar']
    empty_lidar = lidar[:0]
    out, caught = quiet(
        ms_inferencer, dict(radar_5frames=far, lidar=empty_lidar), PROMPTS, calib=ms_frame['calib']
    )
    assert [r['sensors_used'] for r in out] == [[], []]
    assert all(r['bboxes_3d'] == [] for r in out)
    assert any("lies in the model's point range" in m for m in caught)


def test_bad_sensor_input_is_a_clear_error(ms_inferencer, inferencer, ms_frame, tmp_path):
    points, calib = ms_frame['points'], ms_frame['calib']
    cases = [
        (dict(points, sonar=points['lidar']), calib, "unknown sensor 'sonar'"),
        (points, dict(lidar=calib['lidar']), "no calibration of sensor 'radar_5frames'"),
        (
            {'radar_5frames': points['radar_5frames']},
            {'radar_5frames': calib['radar_5frames']},
            "no calibration of the frame sensor 'lidar'",
        ),
        (points['lidar'], calib, 'give points as a dict'),
        ({}, calib, 'no points given'),
        (dict(points, lidar=str(tmp_path / 'no.bin')), calib, 'point file of lidar not found'),
        (dict(lidar=np.zeros((5, 7), np.float32)), None, 'expected (N, 4)'),
    ]
    for pts, cal, message in cases:
        with pytest.raises(InvalidInputError, match=None) as err:
            ms_inferencer(pts, PROMPTS[0], calib=cal)
        assert message in str(err.value) and '\n' not in str(err.value), (message, err.value)
    with pytest.raises(InvalidInputError, match='reads one sensor'):
        inferencer(points, PROMPTS[0])  # a single-sensor model given a dict


# ------------------------------------------------------------------------------ t2r infer
def infer_args(cfg, ckpt, frame, sensors=SENSORS, calibs=SENSORS):
    args = ['infer', cfg, ckpt, '--prompt', PROMPTS[0]]
    for s in sensors:
        args += ['--points', f'{s}={frame["points"][s]}']
    for s in calibs:
        args += ['--calib', f'{s}={frame["calib"][s]}']
    return args


def test_t2r_infer_with_two_sensors_and_with_one(
    ms_config, ms_checkpoint, ms_frame, tmp_path, capsys
):
    out_json = tmp_path / 'out.json'
    args = infer_args(ms_config, ms_checkpoint, ms_frame) + ['--json', str(out_json)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert 'sensors used: radar_5frames, lidar' in out
    assert json.loads(out_json.read_text())[0]['sensors_used'] == list(SENSORS)
    with pytest.warns(UserWarning, match='no points of lidar'):
        assert main(infer_args(ms_config, ms_checkpoint, ms_frame, sensors=['radar_5frames'])) == 0
    assert 'sensors used: radar_5frames\n' in capsys.readouterr().out
    assert main(infer_args(ms_config, ms_checkpoint, ms_frame, ['lidar'], [])) == 0
    assert 'sensors used: lidar\n' in capsys.readouterr().out


def test_t2r_infer_bad_sensor_arguments_are_one_line(ms_config, ms_checkpoint, ms_frame, capsys):
    base = ['infer', ms_config, ms_checkpoint, '--prompt', PROMPTS[0]]
    lidar, radar = ms_frame['points']['lidar'], ms_frame['points']['radar_5frames']
    rc, lc = ms_frame['calib']['radar_5frames'], ms_frame['calib']['lidar']
    cases = [
        (['--points', f'sonar={lidar}'], "unknown sensor 'sonar'"),
        (['--points', 'lidar=/no/such.bin'], '/no/such.bin: point file of lidar not found'),
        (['--points', f'radar_5frames={radar}', '--calib', f'lidar={lc}'],
         "no calibration of sensor 'radar_5frames'"),
        (['--points', f'radar_5frames={radar}', '--calib', f'radar_5frames={rc}'],
         "no calibration of the frame sensor 'lidar'"),
        (['--points', radar], 'give --points SENSOR=FILE'),
        (['--points', f'lidar={lidar}', '--points', f'lidar={lidar}'], "'lidar' given twice"),
        (['--points', f'lidar={lidar}', '--calib', 'lidar=/no/c.txt'],
         '/no/c.txt: calibration file of lidar not found'),
        (['--points', f'radar_5frames={lidar}', '--calib', f'radar_5frames={rc}',
          '--calib', f'lidar={lc}'], lidar),
    ]  # fmt: skip
    for extra, message in cases:
        assert main(base + extra) == 2, extra
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and message in err, (extra, err)


def test_t2r_infer_single_sensor_points_still_take_a_plain_file(frame, checkpoint, capsys):
    cfg = str(config_file(DEMO_CONFIG))
    assert main(['infer', cfg, checkpoint, '--points', frame['points'], '--prompt', 'a car']) == 0
    assert 'sensors used' not in capsys.readouterr().out
    args = ['infer', cfg, checkpoint, '--prompt', 'a car', '--points', f'lidar={frame["points"]}']
    assert main(args) == 2
    assert 'reads one sensor, radar_5frames' in capsys.readouterr().err


def test_t2r_infer_pictures_and_page_draw_both_clouds(
    ms_config, ms_checkpoint, ms_frame, tmp_path, capsys
):

    show, page = tmp_path / 'answer.png', tmp_path / 'answer.html'
    args = infer_args(ms_config, ms_checkpoint, ms_frame)
    args += ['--image', ms_frame['image'], '--show', str(show), '--html', str(page)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f'picture: {show}' in out and f'page: {page}' in out
    text = assert_two_cloud_pictures(show, page, ms_frame)
    fid = ms_frame['id']
    assert f'{fid}.bin + {fid}.bin' in text  # the title names both files


def test_visualize_a_frame_of_one_sensor(ms_inferencer, ms_frame):
    points = {'lidar': ms_frame['points']['lidar']}
    results, _ = quiet(ms_inferencer, points, PROMPTS[0])
    (picture,) = ms_inferencer.visualize(points, results)
    assert picture.ndim == 3 and picture.shape[1] < 1.3 * picture.shape[0]  # the BEV alone
    with pytest.raises(ValueError, match="frame sensor 'lidar'"):
        ms_inferencer.visualize(
            {'radar_5frames': ms_frame['points']['radar_5frames']},
            results,
            image=ms_frame['image'],
            calib={'radar_5frames': ms_frame['calib']['radar_5frames']},
        )


def test_early_fusion_reports_the_sensors_flagged_in_its_cloud(ms_frame):
    """The early-fusion config: one flagged cloud, both sensors needed by its test pipeline."""
    from t2r_plugin.apis import Talk2RadarInferencer
    from t2r_plugin.testing import crop_point_cloud_range, load_config

    cfg = load_config(REPO / SHIPPED.replace('text-routed', 'early-fusion'))
    crop_point_cloud_range(cfg.model, CROP, fast_test=True)
    cfg.model.pts_bbox_head.separate_head.dcn_config.type = 'DCNTorch'
    inferencer = Talk2RadarInferencer(cfg)
    out, _ = quiet(inferencer, ms_frame['points'], PROMPTS[0], calib=ms_frame['calib'])
    assert out[0]['sensors_used'] == list(SENSORS)
    radar = np.fromfile(ms_frame['points']['radar_5frames'], dtype=np.float32).reshape(-1, 7)
    radar[:, 0] += 80.0  # out of range once moved: only the LiDAR is flagged in the cloud
    points = dict(ms_frame['points'], radar_5frames=radar)
    out, _ = quiet(inferencer, points, PROMPTS[0], calib=ms_frame['calib'])
    assert out[0]['sensors_used'] == ['lidar']
    with pytest.raises(InvalidInputError, match="no points of sensor 'radar_5frames'"):
        inferencer({'lidar': ms_frame['points']['lidar']}, PROMPTS[0])


@pytest.fixture(scope='module')
def ef_model(tmp_path_factory) -> tuple:
    """``(config file, checkpoint)`` of the shipped early-fusion config (offline MiniLM),
    cropped as :func:`ms_config`, with initialised weights (seed 0)."""
    import torch
    from mmdet3d.registry import MODELS
    from mmengine.registry import init_default_scope
    from mmengine.runner import save_checkpoint

    from t2r_plugin.testing import crop_point_cloud_range, load_config

    shipped = REPO / SHIPPED.replace('text-routed', 'early-fusion')
    cfg = load_config(shipped)
    crop_point_cloud_range(cfg.model, CROP, fast_test=True)
    cfg.model.pts_bbox_head.separate_head.dcn_config.type = 'DCNTorch'
    tmp = tmp_path_factory.mktemp('ef_infer')
    path = tmp / 'ef.py'
    path.write_text(
        f'_base_ = [{str(shipped)!r}]\nmodel = dict(_delete_=True, **{cfg.model.to_dict()!r})\n'
    )
    init_default_scope('mmdet3d')
    torch.manual_seed(0)
    model = MODELS.build(load_config(path).model)
    model.init_weights()
    meta = dict(dataset_meta=dict(classes=('Pedestrian', 'Cyclist', 'Car')))
    save_checkpoint(dict(state_dict=model.state_dict(), meta=meta), str(tmp / 'ef.pth'))
    return str(path), str(tmp / 'ef.pth')


def test_t2r_infer_early_fusion_with_two_sensors_and_with_one_missing(
    ef_model, ms_frame, tmp_path, capsys
):
    """The early-fusion config through the command: both clouds answered, reported and drawn
    (the picture's camera view and BEV, the page's two layers); a sensor left out is one line
    naming it (its test pipeline needs both), exit status 2 and no picture."""

    cfg, ckpt = ef_model
    show, page = tmp_path / 'answer.png', tmp_path / 'answer.html'
    args = infer_args(cfg, ckpt, ms_frame) + ['--json', str(tmp_path / 'out.json')]
    args += ['--image', ms_frame['image'], '--show', str(show), '--html', str(page)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert 'sensors used: radar_5frames, lidar' in out
    assert json.loads((tmp_path / 'out.json').read_text())[0]['sensors_used'] == list(SENSORS)
    assert_two_cloud_pictures(show, page, ms_frame)

    missing = tmp_path / 'missing.png'
    args = infer_args(cfg, ckpt, ms_frame, sensors=['lidar'], calibs=[])
    assert main(args + ['--show', str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and "no points of sensor 'radar_5frames'" in err, err
    assert not missing.exists()
