"""Bounded resources (issue 24, item 6): prompts run in chunks, point files checked by size.

Many prompts: the answers do not depend on how the prompts are chunked, and 10,000 prompts run
in bounded memory (a subprocess of a small-grid demo model reports its peak; one batch of them
took 22.8 GB on the demo grid before the chunks). Point files: see the probe's ``resources`` cases.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from t2r_plugin.apis import Talk2RadarInferencer
from t2r_plugin.apis.inferencer import DEFAULT_PROMPT_BATCH
from t2r_plugin.config_files import DEMO_CONFIG, config_file
from tests.training.train_setup import subprocess_env

CONFIG = str(config_file(DEMO_CONFIG))

PROMPTS = [
    'the car on the left',
    'pedestrians moving away from us',
    'the cyclist ahead',
    'the parked car 10 m ahead',
    'the person crossing on the right',
]


@pytest.fixture(scope='module')
def points(synthetic_set):
    return str(sorted(Path(synthetic_set.frame_dir('velodyne')).iterdir())[0])


def test_prompt_chunks_give_the_answers_of_one_batch(points):
    inferencer = Talk2RadarInferencer(CONFIG)  # initialised weights: every prompt answers
    assert inferencer.prompt_batch == DEFAULT_PROMPT_BATCH == 16
    inferencer.prompt_batch = len(PROMPTS)
    together = inferencer(points, PROMPTS, score_thr=0.0)
    inferencer.prompt_batch = 2  # chunks of 2, 2, 1
    chunked = inferencer(points, PROMPTS, score_thr=0.0)
    assert [r['prompt'] for r in chunked] == PROMPTS
    assert sum(len(r['scores_3d']) for r in together) > 0
    for a, b in zip(together, chunked, strict=True):
        np.testing.assert_allclose(a['bboxes_3d'], b['bboxes_3d'], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(a['scores_3d'], b['scores_3d'], rtol=1e-4, atol=1e-5)
        assert a['labels_3d'] == b['labels_3d']


def test_prompt_batch_must_be_a_positive_integer():
    for bad in (0, -3, 2.5, True, '4'):
        with pytest.raises(ValueError, match='--prompt-batch must be a positive integer'):
            Talk2RadarInferencer(CONFIG, prompt_batch=bad)


#: The demo model shrunk to what costs little per prompt, every part kept: 2.13 m pillars
#: (24 x 24 cells: the 3rd backbone stage, 3 x 3, still has graph neighbours for GGF's k = 2;
#: 16 x 16 has none) and at most 8 candidate boxes per task before the rotated NMS (with the
#: stock 1000, NMS took 60 % of the time on a 40 x 40 grid). One process: its peak after 16
#: prompts (one chunk), then after 10,000 more (ru_maxrss only grows).
_MANY = """
import resource, sys
from mmengine.config import Config
from t2r_plugin.apis import Talk2RadarInferencer
cfg = Config.fromfile(sys.argv[1])
v = [51.2 / 24, 51.2 / 24, 5]
m = cfg.model
m.data_preprocessor.voxel_layer.voxel_size = v
m.pts_voxel_encoder.voxel_size = v
m.pts_middle_encoder.output_shape = [24, 24]
m.pts_bbox_head.bbox_coder.update(voxel_size=v[:2], max_num=8)
m.train_cfg.pts.update(grid_size=[24, 24, 1], voxel_size=v)
m.test_cfg.pts.update(voxel_size=v[:2], pre_max_size=8, post_max_size=4, max_per_img=8)
inferencer = Talk2RadarInferencer(cfg)
assert inferencer.prompt_batch == 16
def peak_after(n):
    prompts = ['the car on the left', 'the cyclist ahead', 'people walking', 'the van'] * (n // 4)
    results = inferencer(sys.argv[2], prompts, score_thr=0.0)
    assert len(results) == n and [r['prompt'] for r in results] == prompts
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024
print(peak_after(16), peak_after(10_000))
"""


@pytest.mark.slow
def test_ten_thousand_prompts_run_in_bounded_memory(points):
    """10,000 prompts on one frame in the default chunks of 16: the process's peak memory grows
    by less than 1 GB over one chunk's (the results included). In one batch the same 10,000
    took 4.8 GB more on this grid, and 22.8 GB on the demo grid before the chunks."""
    env = subprocess_env(threads=1)  # the repository on the path, one math thread
    proc = subprocess.run(
        [sys.executable, '-c', _MANY, CONFIG, points],
        capture_output=True,
        text=True,
        env=env,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    one_chunk, ten_thousand = (int(x) for x in proc.stdout.split()[-2:])  # MB
    # one chunk's memory, plus the results: not 10,000 / 16 times more
    assert ten_thousand < one_chunk + 1024, (one_chunk, ten_thousand)
