"""Every object of a synthetic Talk2Radar set's frames as a VoD info file inside the set
(``write_object_infos``): what ``Talk2RadarDataset(frame_distractors=PATH)`` reads."""

import os
import os.path as osp

import pytest

from t2r_plugin.datasets.distractors import _object_key
from t2r_plugin.datasets.synthetic.object_infos import OBJECT_INFOS, write_object_infos
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.safe_load import load_info_file


def _objects(path):
    return {
        f['frame_id']: sorted(_object_key(i) for i in f['instances'])
        for f in load_info_file(path)['data_list']
    }


def test_the_file_holds_every_object_of_the_training_frames_and_names_the_sets_points(
    synthetic_set_copy, vod_set
):
    data = synthetic_set_copy
    before = set(os.listdir(osp.join(data.root, data.sensor)))
    path = write_object_infos(data.root, data.seed)
    assert path == osp.join(osp.abspath(data.root), OBJECT_INFOS)
    # only the file is added: the staging folder of the rebuilt scenes is gone
    assert set(os.listdir(osp.join(data.root, data.sensor))) == before | {'vod_infos_train.pkl'}
    # the same objects as `t2r synth --no-prompts` + `t2r create-data --no-prompts` write
    assert _objects(path) == _objects(vod_set.infos['train'])
    samples = load_info_file(data.infos['train'])['data_list']
    frames = _objects(path)
    for s in samples:  # every referent is one of its frame's objects
        assert {_object_key(i) for i in s['instances']} <= set(frames[s['frame_id']])
    assert sum(map(len, frames.values())) > len(
        {(s['frame_id'], _object_key(i)) for s in samples for i in s['instances']}
    )  # and objects no prompt names
    for f in load_info_file(path)['data_list']:  # paths relative to the set's root
        assert osp.isfile(osp.join(data.root, f['lidar_points']['lidar_path']))


def test_another_seed_is_refused_naming_the_label_file_and_writes_nothing(synthetic_set_copy):
    data = synthetic_set_copy
    with pytest.raises(InvalidInputError, match=r'label_2/\d{5}\.txt: an object not in the scene'):
        write_object_infos(data.root, data.seed + 1)
    assert not osp.exists(osp.join(data.root, OBJECT_INFOS))
    assert sorted(os.listdir(data.root)) == ['prompts.jsonl', data.sensor]


def test_a_folder_without_split_files_is_refused(tmp_path):
    with pytest.raises(InvalidInputError, match='train.txt: split file not found'):
        write_object_infos(str(tmp_path), 0)
