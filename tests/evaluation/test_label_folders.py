"""Evaluating KITTI label folders: ``evaluate_label_folders``, ``t2r eval`` and bad input."""

import json
import os

import pytest

from t2r_plugin.cli import main
from t2r_plugin.errors import EvaluationWarning, InvalidInputError
from t2r_plugin.evaluation.functional.annotations import annotation_from_objects
from t2r_plugin.evaluation.functional.vod_eval import evaluate_label_folders
from t2r_plugin.io.kitti import parse_label_lines
from t2r_plugin.testing import random_label_frames, write_label_folders

GT = 'Car 0.00 0 -1.57 600.00 300.00 700.00 400.00 1.50 1.80 4.00 1.00 1.60 10.00 -1.47'
PRED = GT + ' 0.900000'


def write(folder, name, lines):
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, name), 'w') as f:
        f.write(''.join(line + '\n' for line in lines))


@pytest.fixture
def folders(tmp_path):
    gt_dir, pred_dir = write_label_folders(str(tmp_path), random_label_frames(11, 12))
    return gt_dir, pred_dir


def test_result_has_every_figure_and_counts(folders):
    res = evaluate_label_folders(*folders)
    for area in ('EAA', 'DCA'):
        for cls in ('Car', 'Pedestrian', 'Cyclist'):
            for m in ('3d', 'bev', 'aos'):
                for r in ('R11', 'R40'):
                    assert isinstance(res[f'{area}/{cls}_{m}_{r}'], float)
            assert isinstance(res[f'{area}/{cls}_num_gt'], int)
        for key in ('mAP_3d', 'mAP_bev', 'mAOS'):
            assert f'{area}/{key}_R11' in res and f'{area}/{key}_R40' in res
    assert res['num_frames'] == 12 and res['num_missing_pred_files'] == 0
    json.dumps(res)


def test_missing_prediction_files_count_as_no_detections(tmp_path):
    frames = random_label_frames(5, 12)
    gt_dir, pred_dir = write_label_folders(str(tmp_path / 'a'), frames, missing_pred_every=4)
    with pytest.warns(EvaluationWarning, match='3 of 12 frames have no prediction file'):
        res = evaluate_label_folders(gt_dir, pred_dir)
    assert res['num_missing_pred_files'] == 3
    emptied = [(g, [] if i % 4 == 0 else d) for i, (g, d) in enumerate(frames)]
    ref = evaluate_label_folders(*write_label_folders(str(tmp_path / 'b'), emptied))
    assert {k: v for k, v in res.items() if k != 'num_missing_pred_files'} == {
        k: v for k, v in ref.items() if k != 'num_missing_pred_files'
    }


def test_malformed_line_names_file_and_line(tmp_path):
    write(tmp_path / 'gt', '00001.txt', [GT])
    write(tmp_path / 'pred', '00001.txt', [PRED, 'Car 0 0 1.0 2.0'])
    with pytest.raises(InvalidInputError, match=r'00001\.txt:2: malformed KITTI label line'):
        evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'pred'))
    write(tmp_path / 'pred', '00001.txt', [PRED.replace('600.00', '6OO')])
    with pytest.raises(InvalidInputError, match=r"00001\.txt:1: column 'x1' is not a number"):
        evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'pred'))


@pytest.mark.parametrize('value', ['nan', 'NaN', 'inf', '-inf'])
def test_nan_values_are_an_error(tmp_path, value):
    write(tmp_path / 'gt', '00001.txt', [GT.replace('10.00 -1.47', f'{value} -1.47')])
    write(tmp_path / 'pred', '00001.txt', [PRED])
    with pytest.raises(InvalidInputError, match=r"gt/00001\.txt:1: column 'z' is"):
        evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'pred'))
    write(tmp_path / 'gt', '00001.txt', [GT])
    write(tmp_path / 'pred', '00001.txt', [GT + f' {value}'])
    with pytest.raises(InvalidInputError, match=r"pred/00001\.txt:1: column 'score' is"):
        evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'pred'))


def test_unknown_class_names_are_ignored_with_a_count(tmp_path):
    write(tmp_path / 'gt', '00001.txt', [GT, GT.replace('Car', 'Spaceship')])
    write(
        tmp_path / 'pred',
        '00001.txt',
        [PRED, PRED.replace('Car', 'Kar'), PRED.replace('Car', 'Kar')],
    )
    with pytest.warns(EvaluationWarning) as record:
        res = evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'pred'))
    messages = [str(w.message) for w in record]
    assert any('1 ground-truth boxes' in m and 'Spaceship' in m for m in messages)
    assert any('2 predicted boxes' in m and 'Kar' in m for m in messages)
    assert res['num_unknown_gt_names'] == 1 and res['num_unknown_pred_names'] == 2
    assert res['EAA/Car_num_gt'] == 1


def test_empty_or_missing_folders_are_an_error(tmp_path):
    write(tmp_path / 'gt', '00001.txt', [GT])
    os.makedirs(tmp_path / 'empty')
    with pytest.raises(InvalidInputError, match='contains no .txt label files'):
        evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'empty'))
    with pytest.raises(InvalidInputError, match='contains no .txt label files'):
        evaluate_label_folders(str(tmp_path / 'empty'), str(tmp_path / 'gt'))
    with pytest.raises(InvalidInputError, match='does not exist'):
        evaluate_label_folders(str(tmp_path / 'nope'), str(tmp_path / 'gt'))


def test_predictions_without_ground_truth_and_mixed_score_columns(tmp_path):
    write(tmp_path / 'gt', '00001.txt', [GT])
    write(tmp_path / 'pred', '00001.txt', [PRED])
    write(tmp_path / 'pred', '00002.txt', [PRED])
    with pytest.raises(InvalidInputError, match='have no ground-truth file.*00002'):
        evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'pred'))
    os.remove(tmp_path / 'pred' / '00002.txt')
    write(tmp_path / 'pred', '00001.txt', [PRED, GT])
    with pytest.raises(InvalidInputError, match=r'00001\.txt:2: prediction file mixes'):
        evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'pred'))
    write(tmp_path / 'pred', '00001.txt', [GT])
    with pytest.warns(EvaluationWarning, match='no score column'):
        evaluate_label_folders(str(tmp_path / 'gt'), str(tmp_path / 'pred'))


def test_annotation_of_label_lines():
    anno = annotation_from_objects(parse_label_lines([PRED, '', '   '], 'x.txt'))
    assert len(anno['name']) == 1
    assert anno['dimensions'].tolist() == [[4.0, 1.5, 1.8]]  # file h w l -> l h w
    assert anno['score'].tolist() == [0.9]
    line = GT.replace('0.00 0 -1.57', '0.00 2.0 -1.57')
    anno = annotation_from_objects(parse_label_lines([line]))
    assert anno['occluded'].tolist() == [2] and anno['score'].tolist() == [0.0]


def test_cli_eval_prints_table_and_writes_json(folders, tmp_path, capsys):
    out = tmp_path / 'res.json'
    rc = main(['eval', '--gt-labels', folders[0], '--pred-labels', folders[1], '--json', str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert 'Entire annotated area (EAA)' in printed and 'Driving corridor area (DCA)' in printed
    saved = json.loads(out.read_text())
    assert saved == pytest.approx(evaluate_label_folders(*folders))
    assert len([k for k in saved if k.endswith(('_R11', '_R40'))]) == 2 * (3 * 6 + 6)


def test_cli_eval_reports_bad_input_without_traceback(tmp_path, capsys):
    write(tmp_path / 'gt', '00001.txt', [GT])
    write(tmp_path / 'pred', '00001.txt', ['Car 1 2'])
    rc = main(
        ['eval', '--gt-labels', str(tmp_path / 'gt'), '--pred-labels', str(tmp_path / 'pred')]
    )
    assert rc == 2
    assert '00001.txt:1: malformed' in capsys.readouterr().err
