"""`t2r demo --quick` end to end, then `t2r infer` on its checkpoint (the README's main job)."""

import json
import os

import pytest

from t2r_plugin.apis import Talk2RadarInferencer
from t2r_plugin.cli import main
from t2r_plugin.demo import demo_config, text_blind

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo')
    assert main(['demo', '--quick', '--out', str(out)]) == 0
    return out


def test_demo_writes_checkpoints_metrics_and_pictures(demo_out):
    summary = json.loads((demo_out / 'summary.json').read_text())
    assert set(summary['models']) == {'t-radarnet', 'text-blind'}
    for model in summary['models'].values():
        assert os.path.isfile(model['checkpoint'])
        metrics = model['metrics']
        for area in ('EAA', 'DCA'):
            value = metrics[f'Talk2Radar/{area}/mAP_3d_R11']
            assert 0.0 <= value <= 100.0
    assert len(summary['pictures']) >= 2
    for model in summary['models'].values():  # the counterfactual contrasts beside the mAP
        figures = model['prompt_following']
        assert set(figures) == {'grammar', 'paraphrase'}
        assert {'side', 'depth', 'motion', 'speed', 'class'} == set(figures['grammar'])
    blind = summary['models']['text-blind']['prompt_following']['grammar']
    assert all(f['contrast'] == 0 or f['contrast'] != f['contrast'] for f in blind.values())
    for png in summary['pictures']:
        with open(png, 'rb') as f:
            assert f.read(8) == b'\x89PNG\r\n\x1a\n'
    pair = summary['side_pair']  # the "on the left" / "on the right" pictures of one frame
    assert (
        pair is not None
        and len(pair['pictures']) == 2
        and set(pair['left_share'])
        == {
            'left',
            'right',
        }
    )
    assert all(os.path.isfile(p) for p in pair['pictures'])
    assert pair['frame'] not in pair['skipped_frames']
    # frames are skipped for an empty answer: the first answered one is drawn, else the first
    answered = all(share is not None for share in pair['left_share'].values())
    skipped = pair['skipped_frames']
    assert all((f < pair['frame']) == answered for f in skipped)


def test_inferencer_answers_prompts_with_the_demo_checkpoint(demo_out, tmp_path):
    summary = json.loads((demo_out / 'summary.json').read_text())
    ckpt = summary['models']['t-radarnet']['checkpoint']
    cfg_file = summary['models']['t-radarnet']['config']
    # the Runner's dump of the config it trained, named after what it ran
    assert os.path.isfile(cfg_file) and cfg_file.endswith(
        '_ggf_minilm_1xb4-cosine-6iter_talk2radar-radar5.py'
    )
    assert os.path.dirname(cfg_file) == os.path.dirname(ckpt)
    data_root = summary['data_root']
    velodyne = os.path.join(data_root, 'radar_5frames', 'training', 'velodyne')
    points = os.path.join(velodyne, sorted(os.listdir(velodyne))[0])
    calib = points.replace('velodyne', 'calib').replace('.bin', '.txt')

    prompts = [
        'the car on the left',
        'the pedestrian on the right moving away',
        'cyclists 10 to 20 m ahead',
    ]
    inferencer = Talk2RadarInferencer(cfg_file, ckpt)
    results = inferencer(points, prompts, calib=calib)
    assert [r['prompt'] for r in results] == prompts
    singles = [inferencer(points, p)[0] for p in prompts]
    for together, alone in zip(results, singles, strict=True):
        assert together['scores_3d'] == pytest.approx(alone['scores_3d'], abs=1e-5)

    out_json, out_png = tmp_path / 'res.json', tmp_path / 'bev.png'
    args = [
        'infer',
        cfg_file,
        ckpt,
        '--points',
        points,
        '--calib',
        calib,
        '--json',
        str(out_json),
        '--show',
        str(out_png),
    ]
    for p in prompts:
        args += ['--prompt', p]
    assert main(args) == 0
    saved = json.loads(out_json.read_text())
    assert [r['prompt'] for r in saved] == prompts and 'kitti_lines' in saved[0]
    assert out_png.stat().st_size > 0 and (tmp_path / 'bev_1.png').is_file()


def test_text_blind_twin_has_the_same_parts_without_text(tmp_path):
    cfg = demo_config(str(tmp_path), str(tmp_path / 'w'), iters=2, with_text=True)
    blind = text_blind(cfg.model)
    assert blind.type == cfg.model.detector_type
    assert 'text_encoder' not in blind and 'fusion' not in blind
    for key in ('pts_backbone', 'pts_neck', 'pts_bbox_head'):
        assert blind[key] == cfg.model[key]
