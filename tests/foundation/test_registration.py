"""Every plugin module is registered when a config needs it, whatever was imported first.

Registration is per process, so each import order runs in a fresh interpreter:

(a) a config's ``custom_imports = dict(imports=['t2r_plugin'])`` with mmdet3d already imported;
(b) the light ``import t2r_plugin`` first, then mmdet3d's registries and mmengine's Runner;
(c) ``from t2r_plugin.models import GatedGraphFusion`` first, then configs of datasets and
    metrics.

In each, a dataset (with its transforms), a metric, a model, a transform and ``DCNTorch`` are
built from config dicts, and every registered class of the package is found by name.
"""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from t2r_plugin.datasets.synthetic import generate_dataset
from t2r_plugin.datasets.vod_converter import create_info_files
from tests import REPO

#: Builds from config dicts and reports what the registries hold (appended to each preamble).
BUILD_AND_REPORT = """
import json, sys
import torch
from mmcv.cnn import build_conv_layer
from mmengine.registry import MODELS as ROOT_MODELS, Registry
from mmengine.registry import init_default_scope
import mmdet3d.registry as registry
from mmdet3d.registry import DATASETS, METRICS, MODELS, TRANSFORMS

init_default_scope('mmdet3d')
report = dict(pending_before_build=PENDING_BEFORE_BUILD)
pipeline = [dict(type='LoadTalk2RadarPoints', use_features=['x', 'y', 'z', 'RCS']),
            dict(type='LoadAnnotations3D', with_bbox_3d=True, with_label_3d=True),
            dict(type='PromptAwareRandomFlip3D', flip_ratio_bev_horizontal=1.0),
            dict(type='Pack3DDetInputs', keys=['points', 'gt_bboxes_3d', 'gt_labels_3d'],
                 meta_keys=('prompt', 'sample_idx'))]
dataset = DATASET_BUILDER(dict(type='Talk2RadarDataset', data_root=ROOT,
                               ann_file='infos/talk2radar_infos_train.pkl', pipeline=pipeline))
sample = dataset[0]
report['dataset'] = [type(dataset).__name__, list(sample['inputs']['points'].shape)]
metric = METRIC_BUILDER(dict(type='Talk2RadarMetric',
                             ann_file=ROOT + '/infos/talk2radar_infos_val.pkl'))
report['metric'] = [type(metric).__name__, len(metric.infos)]
fusion = MODELS.build(dict(type='GatedGraphFusion', in_channels=8, text_channels=16))
report['model'] = type(fusion).__name__
load = TRANSFORMS.build(dict(type='LoadTalk2RadarPoints', use_features=['x', 'y', 'z']))
info = dataset.get_data_info(0)
report['transform'] = [type(load).__name__, list(load(info)['points'].shape)]
dcn = build_conv_layer(dict(type='DCNTorch'), 4, 6, 3, padding=1)
report['dcn'] = [type(dcn).__name__, list(dcn(torch.zeros(1, 4, 8, 8)).shape)]
report['dcn_v2'] = type(MODELS.build(dict(type='DCNv2Torch', in_channels=4, out_channels=4,
                                           kernel_size=3, padding=1))).__name__
# every plugin entry, and whether looking it up by name (what a config does) finds it
entries, found = {}, {}
for reg in [r for r in vars(registry).values() if isinstance(r, Registry)] + [ROOT_MODELS]:
    names = sorted(k for k, v in reg.module_dict.items()
                   if getattr(v, '__module__', '').startswith('t2r_plugin.'))
    if names:
        entries[f'{reg.scope}::{reg.name}'] = names
        found.update({n: reg.get(n) is reg.module_dict[n] for n in names})
report['entries'] = entries
report['all_found'] = all(found.values())
print('REPORT', json.dumps(report))
"""

PREAMBLES = {
    'a_custom_imports_after_mmdet3d': """
import mmdet3d.registry  # a script or tools/train.py that imported mmdet3d first
from mmengine.config import Config
open(ROOT + '/cfg.py', 'w').write("custom_imports = dict(imports=['t2r_plugin'])\\n")
Config.fromfile(ROOT + '/cfg.py')
import t2r_plugin
PENDING_BEFORE_BUILD = t2r_plugin.lazy.registration_pending()
""",
    'b_light_import_then_runner': """
import sys
import t2r_plugin
assert not {'torch', 'mmengine', 'mmdet3d'} & set(sys.modules), 'import t2r_plugin is heavy'
from mmengine.runner import Runner
from mmengine.evaluator import Evaluator
PENDING_BEFORE_BUILD = t2r_plugin.lazy.registration_pending()
DATASET_BUILDER = lambda cfg: Runner.build_dataloader(
    dict(dataset=cfg, batch_size=1, sampler=dict(type='DefaultSampler', shuffle=False))).dataset
METRIC_BUILDER = lambda cfg: Evaluator(cfg).metrics[0]
""",
    'c_models_first': """
import t2r_plugin
from t2r_plugin.models import GatedGraphFusion
PENDING_BEFORE_BUILD = t2r_plugin.lazy.registration_pending()
""",
}


def expected_entries() -> dict:
    """Plugin entries of the registries once every module of the package that calls
    ``register_module`` is imported (found in the source, not taken from registration)."""
    import ast
    import importlib

    import mmdet3d.registry as registry
    from mmengine.registry import MODELS as ROOT_MODELS
    from mmengine.registry import Registry

    for path in sorted((REPO / 't2r_plugin').rglob('*.py')):
        tree = ast.parse(path.read_text())
        if any(
            isinstance(node, ast.Call) and getattr(node.func, 'attr', '') == 'register_module'
            for node in ast.walk(tree)
        ):
            importlib.import_module('.'.join(path.relative_to(REPO).with_suffix('').parts))
    entries = {}
    for reg in [r for r in vars(registry).values() if isinstance(r, Registry)] + [ROOT_MODELS]:
        names = sorted(
            k
            for k, v in reg.module_dict.items()
            if getattr(v, '__module__', '').startswith('t2r_plugin.')
        )
        if names:
            entries[f'{reg.scope}::{reg.name}'] = names
    return entries


@pytest.fixture(scope='module')
def root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp('registration')
    generate_dataset(str(root), num_frames=6, seed=1)
    create_info_files(str(root), 'radar_5frames', str(root / 'infos'))
    return root


@pytest.mark.parametrize('order', sorted(PREAMBLES))
def test_every_module_is_built_from_configs_in_any_import_order(order, root):
    defaults = 'DATASET_BUILDER = DATASETS.build\nMETRIC_BUILDER = METRICS.build\n'
    script = (
        f'ROOT = {str(root)!r}\n'
        + textwrap.dedent(PREAMBLES[order])
        + BUILD_AND_REPORT.replace(
            "init_default_scope('mmdet3d')\n",
            "init_default_scope('mmdet3d')\n" + ('' if 'BUILDER' in PREAMBLES[order] else defaults),
        )
    )
    proc = subprocess.run(
        [sys.executable, '-c', script], capture_output=True, text=True, cwd=REPO, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [out for out in proc.stdout.splitlines() if out.startswith('REPORT ')][-1]
    report = json.loads(line[len('REPORT ') :])
    # (a): registered at once; (b), (c): only when a registry is first used
    assert report['pending_before_build'] is (order != 'a_custom_imports_after_mmdet3d')
    assert report['dataset'][0] == 'Talk2RadarDataset' and report['dataset'][1][1] == 4
    assert report['metric'][0] == 'Talk2RadarMetric' and report['metric'][1] >= 1
    assert report['model'] == 'GatedGraphFusion'
    assert report['transform'][0] == 'LoadTalk2RadarPoints' and report['transform'][1][1] == 3
    assert report['dcn'] == ['DCNTorch', [1, 6, 8, 8]]
    assert report['dcn_v2'] == 'DCNv2Torch'
    assert report['all_found']
    assert report['entries'] == expected_entries()
