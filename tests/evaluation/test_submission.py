"""``Talk2RadarMetric(format_only=True, submission_dir=...)``: KITTI label files for the test
split (whose labels are not public), one per sample id, no metrics."""

import os

import mmengine
import pytest

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.evaluation.metrics import SUBMISSION_MARKER
from t2r_plugin.io.kitti import read_label_file
from tests.evaluation.metric_helpers import make_infos, run_metric


def without_instances(ann):
    """The info file as the test split has it: calibration and prompts, no instances."""
    data = mmengine.load(ann)
    for info in data['data_list']:
        info.pop('instances')
    mmengine.dump(data, ann)


def test_writes_one_label_file_per_sample_and_computes_nothing(tmp_path):
    ann = str(tmp_path / 'infos.pkl')
    samples = make_infos(ann, num_frames=12)
    evaluated_dir = tmp_path / 'evaluated'
    run_metric(samples, ann_file=ann, pred_label_dir=str(evaluated_dir))  # with ground truth
    without_instances(ann)

    out = tmp_path / 'submission' / 'radar5'
    res = run_metric(samples, ann_file=ann, format_only=True, submission_dir=str(out))
    assert res == {'Talk2Radar/num_samples': 12}  # no figures: there is no ground truth
    names = sorted(n for n in os.listdir(out) if n != SUBMISSION_MARKER)
    assert names == [f'{f:05d}.txt' for f in range(12)]  # one prompt per frame: frame ids
    assert (out / SUBMISSION_MARKER).is_file()  # what a later format_only may replace
    for name in names:
        # the same detections as the evaluated run wrote, 16 columns with the score
        assert (out / name).read_text() == (evaluated_dir / name).read_text()
        for obj in read_label_file(str(out / name)):
            assert obj.score is not None
    assert sum(len(read_label_file(str(out / n))) for n in names) > 0
    assert sorted(os.listdir(tmp_path / 'submission')) == ['radar5']  # nothing left beside it


def test_several_prompts_per_frame_are_named_by_prompt_id(tmp_path):
    ann = str(tmp_path / 'infos.pkl')
    samples = make_infos(ann, num_frames=4, prompts_per_frame=3)
    out = tmp_path / 'sub'
    run_metric(samples, ann_file=ann, format_only=True, submission_dir=str(out))
    assert sorted(os.listdir(out)) == [SUBMISSION_MARKER] + [
        f'{f:05d}_{k}.txt' for f in range(4) for k in range(3)
    ]


def test_a_new_submission_replaces_the_folder_and_a_failed_one_leaves_it(tmp_path):
    ann = str(tmp_path / 'infos.pkl')
    samples = make_infos(ann, num_frames=6)
    out = tmp_path / 'sub'
    out.mkdir()
    (out / 'notes.txt').write_text('a folder of my own\n')
    # a folder this metric did not write is refused before any work, and left as it was
    with pytest.raises(InvalidInputError, match='replaces a submission folder only'):
        run_metric(samples, ann_file=ann, format_only=True, submission_dir=str(out))
    assert os.listdir(out) == ['notes.txt']
    (out / 'notes.txt').unlink()
    run_metric(samples, ann_file=ann, format_only=True, submission_dir=str(out))
    (out / 'stale.txt').write_text('from an earlier split\n')
    run_metric(samples, ann_file=ann, format_only=True, submission_dir=str(out))
    assert sorted(os.listdir(out)) == [SUBMISSION_MARKER] + [f'{f:05d}.txt' for f in range(6)]
    before = {n: (out / n).read_text() for n in os.listdir(out)}

    # a run that fails (a sample predicted twice) keeps the previous submission
    with pytest.raises(InvalidInputError, match='predicted twice'):
        run_metric(samples + samples[:1], ann_file=ann, format_only=True, submission_dir=str(out))
    assert {n: (out / n).read_text() for n in os.listdir(out)} == before
    assert sorted(os.listdir(tmp_path)) == ['infos.pkl', 'sub']


def test_bad_settings(tmp_path):
    ann = str(tmp_path / 'infos.pkl')
    make_infos(ann, num_frames=2)
    with pytest.raises(ValueError, match='format_only=True needs submission_dir'):
        run_metric([], ann_file=ann, format_only=True)
    with pytest.raises(InvalidInputError, match='no predictions'):
        run_metric([], ann_file=ann, format_only=True, submission_dir=str(tmp_path / 's'))
    assert not (tmp_path / 's').exists()
