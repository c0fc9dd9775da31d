"""A short real run with the shipped runtime: progress lines, figures in the logs, slim
checkpoints that resume and load.

The demo config (T-RadarNet at demo size on the Talk2Radar dataset base and the runtime base)
is built with ``RUNNERS.build`` from ``data_root``, a two-iteration schedule and four
validation / test samples only, trains with validation at the end, then tests; a second runner
resumes from the slim checkpoint, and mmdet3d's ``init_model`` and ``Talk2RadarInferencer``
load it.
"""

import json
import os.path as osp
import re
import uuid
from pathlib import Path

import pytest
import torch
from mmengine.config import Config
from mmengine.registry import RUNNERS

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.compat import load_weights_file
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from t2r_plugin.engine import HEADLINE_PATTERN
from t2r_plugin.testing import single_thread

pytestmark = pytest.mark.slow

ENCODER = 'text_encoder.encoder.'


def run_cfg(root: str, work_dir: Path, iters: int, resume: bool = False) -> Config:
    cfg = Config.fromfile(str(config_file(DEMO_CONFIG)))
    cfg.merge_from_dict(
        {
            'data_root': root,
            'work_dir': str(work_dir),
            'experiment_name': f'short_{uuid.uuid4().hex[:8]}',
            'train_cfg.max_iters': iters,
            'train_cfg.val_interval': 2,
            'train_dataloader.batch_size': 2,
            # 4 of the 12 validation samples: enough for the 4 progress lines checked below
            'val_dataloader.dataset.indices': 4,
            'test_dataloader.dataset.indices': 4,
            'default_hooks.checkpoint.interval': 1,
            'default_hooks.checkpoint.max_keep_ckpts': -1,
            'resume': resume,
        }
    )
    cfg.visualizer.pop('name', None)
    return cfg


@pytest.fixture(scope='module')
def short_run(synthetic_set, tmp_path_factory):
    work_dir = tmp_path_factory.mktemp('short_run')
    with single_thread():
        runner = RUNNERS.build(run_cfg(synthetic_set.root, work_dir, iters=2))
        runner.train()
        runner.test()
    log_dir = Path(runner.log_dir)
    stamp = log_dir.name
    return dict(
        runner=runner,
        work_dir=work_dir,
        log=(log_dir / f'{stamp}.log').read_text(),
        train_json=[json.loads(x) for x in (log_dir / 'vis_data' / f'{stamp}.json').open()],
        test_json=json.loads((log_dir / f'{stamp}.json').read_text()),
        root=synthetic_set.root,
    )


def test_every_figure_reaches_the_json_logs_as_a_number(short_run):
    val = [row for row in short_run['train_json'] if 'Talk2Radar/num_samples' in row]
    assert len(val) == 1
    for row in (val[0], short_run['test_json']):
        figures = {k: v for k, v in row.items() if k.startswith('Talk2Radar/')}
        assert len(figures) > 100
        nulls = [k for k, v in figures.items() if v is None]
        assert not nulls, nulls[:5]  # numpy integers used to come out as null
        assert all(isinstance(v, (int, float)) for v in figures.values())
        assert figures['Talk2Radar/num_samples'] > 0
        assert isinstance(figures['Talk2Radar/EAA/Car_num_gt'], int)


def test_the_closing_line_shows_the_headline_figures(short_run):
    test = short_run['test_json']
    n = len(short_run['runner'].test_dataloader)
    (line,) = [
        x for x in short_run['log'].splitlines() if f'Iter(test) [{n}/{n}]' in x and 'Talk2' in x
    ]
    headline = [k for k in test if re.match(HEADLINE_PATTERN, k)]
    assert len(headline) == 10  # 3D AP of 3 classes, mAP and mAOS, in EAA and DCA
    for key in headline:
        assert f'{key}: ' in line
    hidden = len([k for k in test if k.startswith('Talk2Radar/')]) - len(headline)
    assert f'(+{hidden} figures in the tables above and the JSON log)' in line
    assert 'Talk2Radar/EAA/depth_0-10m' not in line and len(line) < 1200
    # the tables the line points to were logged just before it
    assert 'by prompt type' in short_run['log'] and 'by depth' in short_run['log']


def test_the_environment_block_names_the_plugin_copy_that_runs(short_run):
    import t2r_plugin

    block = short_run['log'].split('System environment:', 1)[1].split('Runtime environment:')[0]
    folder = osp.dirname(t2r_plugin.__file__)
    assert f'    Plugin: t2r-plugin {t2r_plugin.__version__} from {folder}\n' in block


def test_short_loops_show_progress(short_run):
    log = short_run['log']
    runner = short_run['runner']
    assert re.search(r'Iter\(train\) \[1/2\]', log) and re.search(r'Iter\(train\) \[2/2\]', log)
    for mode, loader in (('val', runner.val_dataloader), ('test', runner.test_dataloader)):
        n = len(loader)
        assert n < 50  # the configured interval would show nothing
        lines = re.findall(rf'Iter\({mode}\) \[\s*(\d+)/{n}\]\s+eta', log)
        assert len(lines) >= 4, (mode, lines)


def test_checkpoints_leave_out_the_frozen_encoder_and_resume(short_run, tmp_path):
    work_dir = short_run['work_dir']
    ckpt = load_weights_file(work_dir / 'iter_2.pth')
    assert not any(k.startswith(ENCODER) for k in ckpt['state_dict'])
    assert (work_dir / 'iter_2.pth').stat().st_size < 40e6  # MiniLM alone is ~90 MB
    with single_thread():
        resumed = RUNNERS.build(run_cfg(short_run['root'], work_dir, iters=3, resume=True))
        resumed.train()
    assert resumed.iter == 3
    trained = short_run['runner'].model.state_dict()
    # the resumed model started from the slim checkpoint: the encoder is the rebuilt one
    again = resumed.model.text_encoder.encoder.state_dict()
    first = short_run['runner'].model.text_encoder.encoder.state_dict()
    assert all(torch.equal(again[k], first[k]) for k in first)
    assert any(
        not torch.equal(resumed.model.state_dict()[k], trained[k])
        for k in trained
        if k.startswith('text_fusion.')
    )  # and trained on
    log = (Path(resumed.log_dir) / f'{Path(resumed.log_dir).name}.log').read_text()
    assert f'Auto resumed from the latest checkpoint {work_dir / "iter_2.pth"}' in log


def test_init_model_and_the_inferencer_load_slim_checkpoints(short_run, synthetic_set):
    from mmdet3d.apis import init_model

    from t2r_plugin.apis import Talk2RadarInferencer

    ckpt = str(short_run['work_dir'] / 'iter_2.pth')
    config = osp.join(short_run['work_dir'], osp.basename(DEMO_CONFIG))  # the dumped config
    with pytest.warns(UserWarning, match='CPU'):
        model = init_model(config, ckpt, device='cpu')
    inferencer = Talk2RadarInferencer(config, ckpt)
    want = load_weights_file(ckpt)['state_dict']
    for loaded in (model.state_dict(), inferencer.model.state_dict()):
        assert set(loaded) == set(want)
        assert all(torch.equal(loaded[k], want[k]) for k in want)
    frame = sorted(Path(synthetic_set.frame_dir('velodyne')).iterdir())[0]
    (result,) = inferencer(str(frame), 'the car ahead', score_thr=0.0)
    assert len(result['scores_3d']) > 0
