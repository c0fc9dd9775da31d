"""``Talk2RadarMetric`` through mmengine's ``Evaluator``, on an info file written to disk."""

import os

import mmengine
import numpy as np
import pytest
from mmdet3d.registry import METRICS
from mmdet3d.structures import (
    Det3DDataSample,
)

from t2r_plugin.datasets.prompt_tags import infer_prompt_tags
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.evaluation.functional.vod_eval import (
    ENTIRE_AREA,
    VoDEvaluator,
    depth_bin_area,
    evaluate_label_folders,
)
from tests.evaluation.metric_helpers import (  # noqa: E402
    make_infos,
    run_metric,
)


def test_metric_equals_label_folder_evaluation_and_has_breakdowns(tmp_path):
    ann = str(tmp_path / 'infos.pkl')
    samples = make_infos(ann)
    gt_dir, pred_dir = str(tmp_path / 'gt'), str(tmp_path / 'pred')
    res = run_metric(samples, ann_file=ann, pred_label_dir=pred_dir, gt_label_dir=gt_dir)
    assert sorted(os.listdir(pred_dir))[:2] == ['00000.txt', '00001.txt']
    assert len(os.listdir(gt_dir)) == 48
    offline = evaluate_label_folders(gt_dir, pred_dir)
    figures = [k for k in offline if k.startswith(('EAA/', 'DCA/'))]
    assert len(figures) == 2 * (3 * 7 + 6)
    for key in figures:
        assert res[f'Talk2Radar/{key}'] == pytest.approx(offline[key], abs=1e-9), key
    assert 0 < res['Talk2Radar/EAA/Car_3d_R11'] < 100
    assert res['Talk2Radar/num_samples'] == 48

    # breakdowns: the same as evaluating those samples / that depth range directly
    from t2r_plugin.evaluation.functional.annotations import read_annotation

    names = sorted(os.listdir(gt_dir))
    ev = VoDEvaluator(
        [read_annotation(os.path.join(gt_dir, n))[0] for n in names],
        [read_annotation(os.path.join(pred_dir, n))[0] for n in names],
    )
    infos = mmengine.load(ann)['data_list']
    for tag in ('motion', 'depth', 'velocity'):
        mask = np.array([tag in infer_prompt_tags(i['prompt']) for i in infos])
        assert res[f'Talk2Radar/EAA/prompt_{tag}/num_samples'] == mask.sum() > 0
        direct = ev.evaluate(areas=[ENTIRE_AREA], metrics=('3d',), frames=mask)
        for cls in ('Car', 'Pedestrian', 'Cyclist'):
            assert res[f'Talk2Radar/EAA/prompt_{tag}/{cls}_3d_R11'] == pytest.approx(
                direct[f'EAA/{cls}_3d_R11']
            )
    bin_area = depth_bin_area(20, 30)
    direct = ev.evaluate(areas=[bin_area], metrics=('3d',))
    assert res['Talk2Radar/EAA/depth_20-30m/Car_3d_R40'] == pytest.approx(
        direct['depth_20-30m/Car_3d_R40']
    )
    for key in ('0-10m', '10-20m', '30-40m', '40-50m', '50+m'):
        assert f'Talk2Radar/EAA/depth_{key}/mAP_3d_R11' in res

    # The logged table: no ground truth beyond 45 m here, so the 50+m row is '-' (its 0.0
    # figures follow the devkit convention and must not read as failed detections).
    assert res['Talk2Radar/EAA/depth_50+m/Car_num_gt'] == 0
    metrics = {k[len('Talk2Radar/') :]: v for k, v in res.items()}
    from t2r_plugin.evaluation.metrics import Talk2RadarMetric

    lines = Talk2RadarMetric._breakdown_table(
        ['EAA/depth_20-30m', 'EAA/depth_50+m'], metrics, 'depth'
    ).splitlines()
    assert lines[-1].split() == ['EAA/depth_50+m', '-', '-', '-', '-']
    assert lines[-2].split()[1:] == [
        f'{metrics[f"EAA/depth_20-30m/{c}_3d_R11"]:.2f}'
        for c in ('Car', 'Pedestrian', 'Cyclist', 'mAP')
    ]


def test_metric_equals_official_devkit_on_written_files(tmp_path):
    pytest.importorskip('vod.evaluation')
    from test_vod_eval_vs_devkit import assert_same, run_devkit

    ann = str(tmp_path / 'infos.pkl')
    samples = make_infos(ann, num_frames=30, seed=4)
    gt_dir, pred_dir = str(tmp_path / 'gt'), str(tmp_path / 'pred')
    res = run_metric(
        samples,
        ann_file=ann,
        pred_label_dir=pred_dir,
        gt_label_dir=gt_dir,
        breakdowns=(),
        metrics=('3d', 'bev', '2d', 'aos'),
        devkit='pypi-1.0.3',  # the devkit installed in the test run
    )
    devkit = run_devkit(gt_dir, pred_dir)
    assert_same({k[len('Talk2Radar/') :]: v for k, v in res.items()}, devkit)


def test_several_prompts_per_frame_name_files_by_prompt(tmp_path):
    ann = str(tmp_path / 'infos.pkl')
    samples = make_infos(ann, num_frames=6, prompts_per_frame=2)
    res = run_metric(
        samples, ann_file=ann, pred_label_dir=str(tmp_path / 'p'), breakdown_area='DCA'
    )
    assert sorted(os.listdir(tmp_path / 'p'))[:3] == ['00000_0.txt', '00000_1.txt', '00001_0.txt']
    assert 'Talk2Radar/DCA/prompt_motion/Car_3d_R11' in res
    assert 'Talk2Radar/DCA/depth_0-10m/Car_3d_R11' in res
    with pytest.raises(InvalidInputError, match="cannot name label files by 'frame_id'"):
        run_metric(
            samples, ann_file=ann, pred_label_dir=str(tmp_path / 'q'), label_file_names='frame_id'
        )


def test_breakdowns_are_computed_in_both_areas_by_default(tmp_path):
    ann = str(tmp_path / 'infos.pkl')
    samples = make_infos(ann, num_frames=6)
    both = run_metric(samples, ann_file=ann)
    for area in ('EAA', 'DCA'):
        assert f'Talk2Radar/{area}/prompt_motion/num_samples' in both
        assert f'Talk2Radar/{area}/depth_10-20m/Car_3d_R11' in both
    eaa = run_metric(samples, ann_file=ann, breakdown_area='EAA')
    assert not any(k.startswith('Talk2Radar/DCA/prompt_') for k in eaa)
    assert (
        eaa['Talk2Radar/EAA/depth_10-20m/Car_3d_R11']
        == both['Talk2Radar/EAA/depth_10-20m/Car_3d_R11']
    )
    for bad in ('BEV', (), ('EAA', 'EAA')):
        with pytest.raises(ValueError, match='breakdown_area must be EAA, DCA or both'):
            run_metric(samples, ann_file=ann, breakdown_area=bad)


def test_bad_input(tmp_path):
    ann = str(tmp_path / 'infos.pkl')
    samples = make_infos(ann, num_frames=4)
    with pytest.raises(InvalidInputError, match='missing.pkl: info file does not exist'):
        run_metric(samples, ann_file=str(tmp_path / 'missing.pkl'))
    mmengine.dump(dict(foo=1), str(tmp_path / 'bad.pkl'))
    with pytest.raises(InvalidInputError, match='bad.pkl: not a Talk2Radar info file'):
        run_metric(samples, ann_file=str(tmp_path / 'bad.pkl'))
    stray = Det3DDataSample(metainfo=dict(sample_idx=99))
    stray.pred_instances_3d = samples[0].pred_instances_3d
    with pytest.raises(InvalidInputError, match='sample_idx 99, which the info file'):
        run_metric([stray], ann_file=ann)
    data = mmengine.load(ann)
    data['data_list'][0]['prompt_tags'] = ['colour']
    mmengine.dump(data, ann)
    with pytest.raises(InvalidInputError, match='unknown prompt tags'):
        run_metric(samples, ann_file=ann)
    with pytest.raises(ValueError, match='unknown breakdowns'):
        METRICS.build(dict(type='Talk2RadarMetric', ann_file=ann, breakdowns=['size']))
