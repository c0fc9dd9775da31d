"""``VoDDataset`` on the VoD infos of the synthetic set: boxes in the sensor frame with each
frame's own calibration, class sets, points in the camera field of view, and the reader it
shares with ``Talk2RadarDataset``."""

import math
import os.path as osp

import numpy as np
import pytest
from mmdet3d.registry import DATASETS

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.datasets.synthetic import synthesize_frame
from t2r_plugin.datasets.talk2radar_dataset import Talk2RadarDataset
from t2r_plugin.datasets.transforms.camera_fov import points_in_camera_fov
from t2r_plugin.datasets.vod_dataset import VoDDataset
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.vod_release import read_points

LOAD = dict(type='LoadTalk2RadarPoints')
PACK = dict(
    type='Pack3DDetInputs',
    keys=['points', 'gt_bboxes_3d', 'gt_labels_3d'],
    meta_keys=('frame_id', 'sample_idx', 'lidar_path', 'num_fov_dropped_points'),
)


pytestmark = pytest.mark.usefixtures('mmdet3d_scope')


def build(ann_file, **kwargs):
    return DATASETS.build(dict(type='VoDDataset', ann_file=ann_file, **kwargs))


def ann(ds, i):
    """The ground truth of sample ``i`` (``eval_ann_info`` in test mode)."""
    info = ds.get_data_info(i)
    return info['eval_ann_info'] if ds.test_mode else info['ann_info']


def test_boxes_are_the_scene_objects_in_the_sensor_frame(vod_set):
    ds = build(vod_set.infos['train'], test_mode=True)
    assert ds.metainfo['classes'] == ('Pedestrian', 'Cyclist', 'Car')
    checked = 0
    for i in range(len(ds)):
        info = ds.get_data_info(i)
        frame = synthesize_frame(int(info['frame_id']), vod_set.seed, vod_set.sensor)
        gt = ann(ds, i)
        boxes = gt['gt_bboxes_3d'].tensor.numpy()
        assert len(boxes) == len(frame.objects)  # every object of the frame
        for box, label, obj in zip(boxes, gt['gt_labels_3d'], frame.objects, strict=True):
            assert ds.metainfo['classes'][label] == obj.category
            # label files keep 4 decimals of the camera-frame geometry; the yaw turns with the
            # calibration's ~0.5 degree mount rotation (a yaw that ignored it is 0.009 rad off)
            np.testing.assert_allclose(box[:3], obj.center, atol=1e-3)
            np.testing.assert_allclose(box[3:6], obj.size, atol=1e-3)
            assert abs(math.remainder(box[6] - obj.heading, 2 * math.pi)) < 1e-3
            checked += 1
    assert checked > 20


def test_any_class_set_through_metainfo(vod_set, tmp_path):
    data = vod_set.copy_to(tmp_path / 'vod')
    frame_id = data.split_ids('train')[0]
    with open(osp.join(data.frame_dir('label_2'), frame_id + '.txt'), 'a') as f:
        f.write(
            'bicycle 0 1 -1.20 300.00 600.00 340.00 660.00 1.00 0.50 1.70 -5.00 1.60 14.00 1.57\n'
        )
    from t2r_plugin.datasets.vod_converter import create_info_files

    infos = create_info_files(
        data.root, 'radar_5frames', str(tmp_path / 'infos'), with_prompts=False
    )
    cars = build(infos['train'], metainfo=dict(classes=['Car']), test_mode=True)
    both = build(infos['train'], metainfo=dict(classes=['bicycle', 'Car']), test_mode=True)
    default = build(infos['train'], test_mode=True)
    for i in range(len(default)):
        names = [inst['name'] for inst in default.get_data_info(i)['instances']]
        assert list(ann(cars, i)['gt_labels_3d']) == [0] * names.count('Car')
        labels = list(ann(both, i)['gt_labels_3d'])
        assert sorted(labels) == sorted([0] * names.count('bicycle') + [1] * names.count('Car'))
        # the bicycle is an ignored instance for the VoD classes, and still in the info
        assert len(ann(default, i)['gt_labels_3d']) == len(names) - names.count('bicycle')
    assert (
        tuple(both.metainfo['classes']) == ('bicycle', 'Car') and len(both.metainfo['palette']) == 2
    )
    gt = ann(both, 0)  # the frame the bicycle was added to
    bicycle = gt['gt_bboxes_3d'].tensor[gt['gt_labels_3d'] == 0][0].numpy()
    # camera (x -5, y 1.6, z 14) -> about 14 m ahead of and 5 m left of the radar, on the ground
    assert 12 < bicycle[0] < 16 and 3.5 < bicycle[1] < 6.5


def test_points_are_filtered_to_the_camera_field_of_view(vod_set):
    plain = build(vod_set.infos['train'], pipeline=[LOAD, PACK], test_mode=True)
    fov = build(
        vod_set.infos['train'], pipeline=[LOAD, dict(type='CameraFOVFilter'), PACK], test_mode=True
    )
    dropped = kept_object_points = object_points = 0
    for i in range(len(plain)):
        info = plain.get_data_info(i)
        cam = info['images']['CAM2']
        raw = read_points(info['lidar_points']['lidar_path'], 7)
        mask = points_in_camera_fov(
            raw[:, :3], cam['lidar2cam'], cam['cam2img'], (cam['height'], cam['width'])
        )
        assert plain[i]['inputs']['points'].shape == (len(raw), 7)
        out = fov[i]
        np.testing.assert_array_equal(out['inputs']['points'].numpy(), raw[mask])
        assert out['data_samples'].metainfo['num_fov_dropped_points'] == (~mask).sum()
        dropped += (~mask).sum()
        owner = synthesize_frame(int(info['frame_id']), vod_set.seed, vod_set.sensor).point_owner
        object_points += (owner >= 0).sum()
        kept_object_points += (mask & (owner >= 0)).sum()
    assert dropped > 0  # radar clutter beyond the camera's view
    assert kept_object_points > 0.9 * object_points  # the annotated objects are in view


def test_foreign_and_label_less_infos_are_refused(vod_set, synthetic_set):
    with pytest.raises(InvalidInputError, match='create-data --no-prompts'):
        build(synthetic_set.infos['train'])
    with pytest.raises(InvalidInputError, match='without --no-prompts'):
        DATASETS.build(dict(type='Talk2RadarDataset', ann_file=vod_set.infos['train']))
    with pytest.raises(InvalidInputError, match="'test' split has no labels"):
        build(vod_set.infos['test'])
    assert len(build(vod_set.infos['test'], test_mode=True)) == len(vod_set.split_ids('test'))


def test_training_drops_frames_without_a_configured_object(vod_set):
    classes = dict(classes=['Pedestrian'])
    evaluated = build(vod_set.infos['train'], metainfo=classes, test_mode=True)
    trained = build(vod_set.infos['train'], metainfo=classes)
    with_pedestrian = sum(len(ann(evaluated, i)['gt_labels_3d']) > 0 for i in range(len(evaluated)))
    assert 0 < len(trained) == with_pedestrian < len(evaluated)


def test_talk2radar_dataset_is_the_same_reader_with_prompts(vod_set, synthetic_set):
    """Same scenes: a Talk2Radar referent has the box of the VoD object it is."""
    assert issubclass(Talk2RadarDataset, VoDDataset)
    vod = build(vod_set.infos['train'], test_mode=True)
    t2r = DATASETS.build(
        dict(type='Talk2RadarDataset', ann_file=synthetic_set.infos['train'], test_mode=True)
    )
    vod_boxes = {
        vod.get_data_info(i)['frame_id']: ann(vod, i)['gt_bboxes_3d'].tensor
        for i in range(len(vod))
    }
    referents = 0
    for i in range(len(t2r)):
        info = t2r.get_data_info(i)
        assert info['prompt'] and info['prompt_tags'] is not None
        for box in ann(t2r, i)['gt_bboxes_3d'].tensor:
            assert (vod_boxes[info['frame_id']] - box).abs().max(dim=1).values.min() < 1e-5
            referents += 1
    assert referents > 0


def test_a_calibration_that_is_not_upright_is_refused_naming_the_file(vod_set, tmp_path):
    """A yaw between frames whose vertical axes disagree has no meaning: refused, not guessed."""
    import mmengine

    from t2r_plugin.io.safe_load import load_info_file

    data = load_info_file(vod_set.infos['train'])
    data['data_list'][1]['images']['CAM2']['lidar2cam'] = np.eye(4).tolist()
    bad = tmp_path / 'bad_infos.pkl'
    mmengine.dump(data, bad)
    frame = data['data_list'][1]['frame_id']
    with pytest.raises(InvalidInputError, match=rf'bad_infos.pkl: frame {frame}: lidar2cam .*up'):
        build(str(bad), test_mode=True)
