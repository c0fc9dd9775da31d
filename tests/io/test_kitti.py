"""One KITTI rule set: every route (the reader, ``create-data``, ``t2r eval`` on ground truth and
on predictions) accepts and refuses the same label lines; round trips; calibration refusals;
the shared geometry (angles, camera-box corners, image boxes)."""

import math
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from t2r_plugin.cli import main
from t2r_plugin.datasets.synthetic import generate_dataset
from t2r_plugin.datasets.vod_converter import create_info_files
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.geometry import (
    camera_box_corners,
    image_box_extent,
    image_boxes,
    observation_angle,
    wrap_angle,
)
from t2r_plugin.io.kitti import (
    GEOMETRY_DECIMALS,
    LABEL_COLUMNS,
    SCORE_DECIMALS,
    KittiObject,
    calib_to_matrices,
    format_label_line,
    parse_label_line,
    parse_label_lines,
    read_calib,
    read_label_file,
    write_calib,
    write_label_file,
)

SENSOR = 'radar_5frames'
CAR = 'Car 0.00 0 -1.57 600.00 300.00 700.00 400.00 1.50 1.80 4.00 1.00 1.60 10.00 -1.47'
DONTCARE = 'DontCare -1 -1 -10 800.00 500.00 900.00 600.00 -1 -1 -1 -1000 -1000 -1000 -10'


def car(**columns) -> str:
    """The CAR line with some columns replaced (by KITTI column name)."""
    fields = CAR.split()
    for name, value in columns.items():
        fields[LABEL_COLUMNS.index(name)] = str(value)
    return ' '.join(fields)


#: (label line, None if accepted else the problem every route reports with file:line)
CASES = [
    (CAR, None),
    (DONTCARE, None),
    (car(occluded='2.0'), None),  # integer-valued
    (car(occluded='1.7'), 'occlusion level must be an integer, got 1.7'),
    (car(h='-1.50'), r'box size \(h, w, l\) = \(-1\.5, 1\.8, 4\) must be > 0'),
    (car(l='0'), r'box size .* must be > 0'),
    (car(h=-1, w=-1, l=-1), r'box size .* \(only DontCare rows may carry the -1 -1 -1 sentinel\)'),
    (DONTCARE.replace('-1 -1 -1 -1000', '0 0 0 -1000'), r'box size .* must be > 0'),
    (car(z='nan'), r"column 'z' is nan \(NaN or inf\)"),
    (car(x1='inf'), r"column 'x1' is inf \(NaN or inf\)"),
    (car(y='one'), r"column 'y' is not a number: 'one'"),
    (' '.join(CAR.split()[:10]), 'malformed KITTI label line with 10 columns'),
    (CAR + ' 0.9 7', 'malformed KITTI label line with 17 columns'),
]
IDS = [f'case{i}' for i in range(len(CASES))]


@pytest.fixture(scope='module')
def small_set(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp('kitti_rules') / 'synth'
    generate_dataset(str(root), num_frames=4, seed=2)
    os.remove(root / 'prompts.jsonl')  # the release layout: label_2 files are the referents
    return root


def _first_train_frame(root: Path) -> str:
    return (root / SENSOR / 'ImageSets' / 'train.txt').read_text().split()[0]


def _check(route, problem, source):
    """Run ``route``; it must pass (problem None) or fail naming ``source`` and the problem."""
    if problem is None:
        return route()
    with pytest.raises(InvalidInputError, match=re.escape(source) + ': ' + problem):
        route()


@pytest.mark.parametrize('line, problem', CASES, ids=IDS)
def test_one_rule_set_for_every_route(line, problem, small_set, tmp_path, capsys):
    # the reader itself
    _check(lambda: parse_label_line(line, 'x.txt:3'), problem, 'x.txt:3')
    # create-data: the line appended to a frame's label_2 file
    root = tmp_path / 'set'
    shutil.copytree(small_set, root)
    label = root / SENSOR / 'training' / 'label_2' / (_first_train_frame(root) + '.txt')
    lines = label.read_text().splitlines() + [line]
    label.write_text('\n'.join(lines) + '\n')
    _check(
        lambda: create_info_files(str(root), SENSOR, str(tmp_path / 'infos')),
        problem,
        f'{label}:{len(lines)}',
    )
    # t2r eval: the line in a ground-truth file, and with a score in a prediction file
    gt, pred = tmp_path / 'gt', tmp_path / 'pred'
    for folder, text in ((gt, line), (pred, CAR + ' 0.5')):
        folder.mkdir()
        (folder / '00001.txt').write_text(text + '\n')
    _check(lambda: read_label_file(gt / '00001.txt'), problem, f'{gt / "00001.txt"}:1')
    code = main(['eval', '--gt-labels', str(gt), '--pred-labels', str(pred)])
    err = capsys.readouterr().err
    assert (
        (code == 0)
        if problem is None
        else (code == 2 and re.search(re.escape(f'{gt / "00001.txt"}:1: ') + problem, err))
    ), err
    if len(line.split()) == 15:
        (gt / '00001.txt').write_text(CAR + '\n')
        (pred / '00001.txt').write_text(line + ' 0.5\n')
        code = main(['eval', '--gt-labels', str(gt), '--pred-labels', str(pred)])
        err = capsys.readouterr().err
        assert (
            (code == 0)
            if problem is None
            else (code == 2 and re.search(re.escape(f'{pred / "00001.txt"}:1: ') + problem, err))
        ), err


def test_non_utf8_bytes_name_file_and_line(small_set, tmp_path, capsys):
    root = tmp_path / 'set'
    shutil.copytree(small_set, root)
    label = root / SENSOR / 'training' / 'label_2' / (_first_train_frame(root) + '.txt')
    label.write_bytes(label.read_bytes() + b'Caf\xe9 0.00 0 0 1 2 3 4 1 1 1 1 1 1 0 1\n')
    lineno = len(label.read_bytes().splitlines())
    with pytest.raises(
        InvalidInputError, match=re.escape(f'{label}:{lineno}: not UTF-8 text (byte 0xe9')
    ):
        create_info_files(str(root), SENSOR, str(tmp_path / 'infos'))
    gt = tmp_path / 'gt'
    gt.mkdir()
    (gt / '00001.txt').write_bytes(CAR.encode() + b'\n\xff\xfe\n')
    pred = tmp_path / 'pred'
    pred.mkdir()
    (pred / '00001.txt').write_text(CAR + ' 0.5\n')
    assert main(['eval', '--gt-labels', str(gt), '--pred-labels', str(pred)]) == 2
    assert f'{gt / "00001.txt"}:2: not UTF-8 text (byte 0xff' in capsys.readouterr().err
    # a byte-order mark is not part of the first class name
    (gt / '00001.txt').write_bytes(b'\xef\xbb\xbf' + CAR.encode() + b'\n')
    assert read_label_file(gt / '00001.txt')[0].name == 'Car'


def test_predictions_do_not_mix_score_columns(tmp_path):
    with pytest.raises(InvalidInputError, match=r'p\.txt:3: prediction file mixes'):
        parse_label_lines([CAR + ' 0.5', '', CAR], 'p.txt', prediction=True)
    assert len(parse_label_lines([CAR + ' 0.5', CAR], 'gt.txt')) == 2  # ground truth may


def test_round_trip_at_the_documented_precision(tmp_path):
    rng = np.random.default_rng(0)
    objects = [
        KittiObject(
            name=str(rng.choice(['Car', 'Pedestrian', 'Cyclist'])),
            truncated=float(rng.random()),
            occluded=int(rng.integers(0, 3)),
            alpha=float(rng.uniform(-3, 3)),
            bbox=sorted(rng.uniform(0, 1900, 2).tolist())
            + sorted(rng.uniform(0, 1200, 2).tolist()),
            dimensions=rng.uniform(0.3, 5, 3).tolist(),
            location=[float(rng.uniform(-10, 10)), 1.5, float(rng.uniform(2, 50))],
            rotation_y=float(rng.uniform(-3, 3)),
            score=float(rng.random()),
        )
        for _ in range(50)
    ]
    path = tmp_path / 'labels.txt'
    write_label_file(path, objects)
    back = read_label_file(path, prediction=True)
    for a, b in zip(objects, back, strict=True):
        assert (a.name, a.occluded) == (b.name, b.occluded)
        assert abs(a.truncated - b.truncated) <= 0.005
        for key in ('alpha', 'bbox', 'dimensions', 'location', 'rotation_y'):
            assert np.allclose(getattr(a, key), getattr(b, key), atol=0.5 * 10**-GEOMETRY_DECIMALS)
        assert abs(a.score - b.score) <= 0.5 * 10**-SCORE_DECIMALS
    write_label_file(tmp_path / 'again.txt', back)
    assert (tmp_path / 'again.txt').read_bytes() == path.read_bytes()  # a fixed point
    # 15 columns without the score; a score is needed to write 16
    assert len(format_label_line(back[0], with_score=False).split()) == 15
    with pytest.raises(ValueError, match='no score'):
        format_label_line(parse_label_line(CAR, 'x'), with_score=True)
    with pytest.raises(ValueError, match='NaN or inf'):
        format_label_line(
            KittiObject('Car', 0, 0, math.nan, [0, 0, 1, 1], [1, 1, 1], [0, 0, 5], 0.0),
            with_score=False,
        )


IDENTITY_P = 'P2: 700 0 600 0 0 700 200 0 0 0 1 0'
ROTATION = '1 0 0 0 1 0 0 0 1'
TR = 'Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0.9 1 0 0 1.4'


ZEROS_3X4 = ' '.join(['0'] * 12)


@pytest.mark.parametrize(
    'text, problem',
    [
        (
            f'{IDENTITY_P}\nR0_rect: {ROTATION}\n{TR}\n{IDENTITY_P}',
            r':4: P2 is given twice \(first on line 1\)',
        ),
        (
            f'P2: {ZEROS_3X4}\nR0_rect: {ROTATION}\n{TR}',
            r':1: P2 is singular .* not a valid camera projection',
        ),
        (
            f'{IDENTITY_P}\nR0_rect: 1 0 0 0 1 0 0 0 0\n{TR}',
            r':2: R0_rect is singular \(its left 3x3 has rank 2\)',
        ),
        (
            f'{IDENTITY_P}\nR0_rect: {ROTATION}\nTr_velo_to_cam: {ZEROS_3X4}',
            r':3: Tr_velo_to_cam is singular',
        ),
        (f'P2:\nR0_rect: {ROTATION}\n{TR}', r':1: P2 has no values'),
        (
            f'{IDENTITY_P}\nR0_rect: {ROTATION}\nTr_velo_to_cam: 1 2 3',
            r':3: Tr_velo_to_cam has 3 values, expected 12',
        ),
        (
            f'{IDENTITY_P}\nR0_rect: {ROTATION}\nTr_velo_to_cam: 1 0 0 x 0 1 0 0 0 0 1 0',
            r':3: Tr_velo_to_cam holds a non-numeric value',
        ),
        (f'{IDENTITY_P}\nR0_rect: 1 0 0 0 nan 0 0 0 1\n{TR}', r':2: R0_rect holds NaN or inf'),
        (f'{IDENTITY_P}\n{TR}', r': calibration lacks R0_rect'),
    ],
)
def test_calibration_refusals(text, problem, tmp_path):
    path = tmp_path / 'calib.txt'
    path.write_text(text + '\n')
    with pytest.raises(InvalidInputError, match=re.escape(str(path)) + problem):
        read_calib(path)


def test_calibration_accepts_vod_files_and_round_trips(tmp_path):
    path = tmp_path / 'calib.txt'
    path.write_text(f'{IDENTITY_P}\nR0_rect: {ROTATION}\n{TR}\nTr_imu_to_velo:\n')
    calib = read_calib(path)  # VoD's empty Tr_imu_to_velo is allowed
    assert set(calib) == {'P2', 'R0_rect', 'Tr_velo_to_cam'}
    write_calib(tmp_path / 'out.txt', **calib)
    again = read_calib(tmp_path / 'out.txt')
    for key, value in calib.items():
        np.testing.assert_array_equal(again[key], value)
    mats = calib_to_matrices(again)
    np.testing.assert_allclose(mats['lidar2img'], mats['cam2img'] @ mats['lidar2cam'])
    with pytest.raises(ValueError, match='calibration lacks R0_rect'):
        calib_to_matrices(dict(P2=calib['P2'], Tr_velo_to_cam=calib['Tr_velo_to_cam']))


def test_angles():
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert isinstance(wrap_angle(4.0), float)
    np.testing.assert_allclose(
        wrap_angle(np.array([0.0, 2 * np.pi + 0.5, -np.pi - 0.5])), [0.0, 0.5, np.pi - 0.5]
    )
    assert observation_angle(0.3, 2.0, 10.0) == pytest.approx(0.3 - math.atan2(2.0, 10.0))
    np.testing.assert_allclose(
        observation_angle(np.array([0.3]), np.array([2.0]), np.array([10.0])),
        [0.3 - math.atan2(2, 10)],
    )


def test_camera_box_corners_are_mmdet3d_corners():
    import torch
    from mmdet3d.structures import CameraInstance3DBoxes

    boxes = np.array([[1.0, 1.6, 15.0, 4.0, 1.5, 1.8, 0.3], [-3, 1.2, 8, 0.7, 1.7, 0.6, -2.5]])
    ours = camera_box_corners(boxes[:, :3], boxes[:, 3:6], boxes[:, 6])
    ref = CameraInstance3DBoxes(torch.tensor(boxes, dtype=torch.float64)).corners.numpy()
    # the same point set (mmdet3d orders corners its own way)
    for a, b in zip(ours, ref, strict=True):
        assert np.abs(a[:, None, :] - b[None, :, :]).sum(-1).min(1).max() < 1e-5  # float32


def test_image_boxes_clip_at_the_near_plane_and_the_image():
    P2 = np.array([[700.0, 0, 600, 0], [0, 700, 200, 0], [0, 0, 1, 0]])
    corners = camera_box_corners(
        np.array([[0, 1.5, 10], [0, 1.5, 0.5], [0, 1.5, -20], [30, 1.5, 5]]),
        np.array([[4, 1.5, 1.8]] * 4),
        np.zeros(4),
    )
    extent, visible = image_box_extent(corners, P2)
    assert visible.tolist() == [True, True, False, True]
    assert np.isfinite(extent[:2]).all()  # a box through the camera plane: finite
    bbox, valid = image_boxes(corners, P2, (400, 1200))
    assert valid.tolist() == [True, True, False, False]
    assert (bbox[:, [0, 2]] <= 1199).all() and (bbox[:, [1, 3]] <= 399).all()
    assert bbox[1][[0, 2]].tolist() == [0.0, 1199.0]  # reaches past both sides: clipped
    assert bbox[2].tolist() == [0.0] * 4
