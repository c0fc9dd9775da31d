"""The hardening probe's machinery: a case's context, its observed outcome, the classifier
and the helpers cases share (the probe modules register their own cases)."""

from __future__ import annotations

import contextlib
import os
import pickle
import re
import shutil
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional

from t2r_plugin.errors import InvalidInputError
from tests import REPO

from .probe_helpers import PROBE_OUTCOMES, metric_samples, verdict_of

SENSOR = 'radar_5frames'
CAR = 'Car 0.00 0 -1.57 100.0 200.0 300.0 400.0 1.50 1.80 4.00 1.0 1.6 12.0 -1.57'
CLEAR_TYPES = (InvalidInputError, ValueError, OSError)


# --------------------------------------------------------------------------------------------
# the machinery


@dataclass
class Observed:
    """What a case's input led to."""

    rc: Optional[int] = None  # exit status (command line), None for the API
    out: str = ''
    err: str = ''
    exc: Optional[BaseException] = None
    value: object = None
    warnings: List[str] = field(default_factory=list)


@dataclass
class Case:
    surface: str
    name: str
    run: Callable[['Ctx'], Observed]
    expect: str  # 'error' or 'fallback'
    needle: str = ''  # regex the error text must match
    check: Optional[Callable[['Ctx', Observed], bool]] = None  # the documented fallback
    slow: bool = False


class Ctx:
    """A case's world: its own copy of a small dataset, earlier outputs, a marker path."""

    def __init__(self, tmp: Path, pristine: Path, infos: Path, checkpoints: dict, config: str):
        self.tmp = tmp
        self.root = tmp / 'data'
        shutil.copytree(pristine, self.root)
        self.out = tmp / 'infos'  # the outputs of an earlier create-data run
        shutil.copytree(infos, self.out)
        self.marker = tmp / 'marker'
        self.checkpoints = checkpoints
        self.config = config
        self._point_infos_at_copy()
        self.protected: List[Path] = [self.out, self.training / 'label_2']
        self.forbidden: List[Path] = []  # paths that must not exist afterwards
        self._before: Optional[Dict[Path, dict]] = None

    def _point_infos_at_copy(self) -> None:
        """The copied info files name this case's copy as their data_root."""
        from t2r_plugin.io.safe_load import load_info_file

        for path in self.out.glob('*.pkl'):
            data = load_info_file(path)
            data['metainfo']['data_root'] = str(self.root)
            path.write_bytes(pickle.dumps(data, protocol=2))

    # layout
    @property
    def sensor_dir(self) -> Path:
        return self.root / SENSOR

    @property
    def training(self) -> Path:
        return self.sensor_dir / 'training'

    def split_ids(self, split: str) -> List[str]:
        return (self.sensor_dir / 'ImageSets' / f'{split}.txt').read_text().split()

    def frame(self, kind: str, ext: str = '.txt', split: str = 'train') -> Path:
        return self.training / kind / (self.split_ids(split)[0] + ext)

    @property
    def ann(self) -> str:
        return str(self.out / 'talk2radar_infos_val.pkl')

    def release_only(self) -> None:
        """Drop the manifest: prompts and referents from prompt/ and label_2/."""
        (self.root / 'prompts.jsonl').unlink()

    # protection
    def freeze(self) -> None:
        self._before = {p: fingerprint(p) for p in self.protected}

    def changed(self) -> List[str]:
        out = [str(p) for p in self.protected if fingerprint(p) != (self._before or {}).get(p)]
        return out + [f'{p} was created' for p in self.forbidden if os.path.lexists(p)]

    # running
    def cli(self, *args: str) -> Observed:
        from t2r_plugin.cli import main

        obs = Observed()
        self.freeze()  # what the command may not change, as it is right before it runs
        with tempfile.TemporaryFile('w+') as out, tempfile.TemporaryFile('w+') as err:
            with no_mmengine_logger(), warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter('always')
                with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                    try:
                        obs.rc = main([str(a) for a in args])
                    except SystemExit as exit_:  # argparse
                        obs.rc = exit_.code
            out.seek(0)
            err.seek(0)
            obs.out, obs.err = out.read(), err.read()
        obs.warnings = [str(w.message) for w in caught]
        return obs

    def api(self, fn: Callable[[], object]) -> Observed:
        obs = Observed()
        self.freeze()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always')
            try:
                obs.value = fn()
            except BaseException as exc:  # classified below
                obs.exc = exc
        obs.warnings = [str(w.message) for w in caught]
        return obs


@contextlib.contextmanager
def no_mmengine_logger():
    """Run a light command as in its own process: no mmengine logger exists there.

    Other tests of the session create mmengine loggers, which would take the converter's
    progress lines (its log goes to an existing logger, else to stdout).
    """
    import sys

    logging = sys.modules.get('mmengine.logging')
    saved = dict(logging.MMLogger._instance_dict) if logging else {}
    if logging:
        logging.MMLogger._instance_dict.clear()
    try:
        yield
    finally:
        if logging:
            logging.MMLogger._instance_dict.update(saved)


def fingerprint(path: Path) -> dict:
    if path.is_file():
        return {'': path.read_bytes()}
    if not path.exists():
        return {}
    return {str(p.relative_to(path)): p.read_bytes() for p in path.rglob('*') if p.is_file()}


def classify(c: Case, obs: Observed, ctx: Ctx):
    """(class, detail) of an outcome; class is 'clear error', 'documented fallback' or 'defect'."""
    if ctx.marker.exists():
        return 'defect', 'security: the payload ran'
    changed = ctx.changed()
    if changed:
        return 'defect', f'data loss: {changed}'
    if obs.rc is not None:  # the command line
        if 'Traceback' in obs.err:
            return 'defect', f'traceback: {obs.err[-300:]}'
        if obs.rc == 2:
            errors = [line for line in obs.err.splitlines() if ': error: ' in line]
            others = [  # argparse's usage lines and third-party progress bars aside
                line
                for line in obs.err.splitlines()
                if line.strip()
                and '%|' not in line
                and ': error: ' not in line
                and not line.startswith('usage:')
                and not line.startswith(' ')
            ]
            if len(errors) != 1 or others:
                return 'defect', f'unclear: not one error line: {obs.err!r}'
            if c.needle and not re.search(c.needle, errors[0]):
                return 'defect', f'unclear: {errors[0]!r} does not match {c.needle!r}'
            return 'clear error', errors[0]
        if obs.rc == 0:
            if c.check is not None and c.check(ctx, obs):
                return 'documented fallback', obs.out[-200:]
            return 'defect', f'silent wrong result: exit 0 ({obs.err[-300:]!r})'
        return 'defect', f'traceback: exit {obs.rc}: {obs.err[-300:]!r}'
    if obs.exc is not None:
        text = str(obs.exc)
        if not isinstance(obs.exc, CLEAR_TYPES):
            return 'defect', f'traceback: {type(obs.exc).__name__}: {text[:300]}'
        if '\n' in text.strip():
            return 'defect', f'unclear: several lines: {text[:300]!r}'
        if c.needle and not re.search(c.needle, text):
            return 'defect', f'unclear: {text[:300]!r} does not match {c.needle!r}'
        return 'clear error', text
    if c.check is not None and c.check(ctx, obs):
        return 'documented fallback', repr(obs.value)[:200]
    # what was observed, for a case that fails only in some runs (the interrupt probes)
    seen = f'value {obs.value!r}'[:120]
    if getattr(obs, 'err', None):
        seen += f', stderr ...{obs.err[-300:]!r}'
    return 'defect', f'silent wrong result: accepted ({seen})'


# --------------------------------------------------------------------------------------------
# helpers for the cases


def write_calib_text(path: Path, edit: Callable[[List[str]], List[str]]) -> None:
    lines = path.read_text().splitlines()
    path.write_text('\n'.join(edit(lines)) + '\n')


def calib_line(key: str, values: str) -> Callable[[List[str]], List[str]]:
    return lambda lines: [f'{key}: {values}' if ln.startswith(f'{key}:') else ln for ln in lines]


def append_label(ctx: Ctx, line: str) -> Path:
    path = ctx.frame('label_2')
    path.write_text(path.read_text() + line + '\n')
    return path


def hostile_infos(ctx: Ctx, payload: object, where: str = 'prompt') -> str:
    from t2r_plugin.io.safe_load import load_info_file

    data = load_info_file(ctx.ann)
    data['data_list'][0][where] = payload
    path = ctx.tmp / 'hostile_infos.pkl'
    path.write_bytes(pickle.dumps(data, protocol=2))
    return str(path)


class _Call:
    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


def edited_infos(ctx: Ctx, edit: Callable[[dict], object], name: str = 'edited.pkl') -> str:
    from t2r_plugin.io.safe_load import load_info_file

    data = load_info_file(ctx.ann)
    result = edit(data)  # an edit in place, or a new object (a list.pop result is not one)
    data = result if isinstance(result, (dict, list)) else data
    path = ctx.tmp / name
    path.write_bytes(pickle.dumps(data, protocol=2))
    return str(path)


def build_dataset(ctx: Ctx, ann: str, data_root='given', test_mode=True, index=None):
    import copy

    from mmdet3d.registry import DATASETS
    from mmengine.config import Config
    from mmengine.registry import init_default_scope

    init_default_scope('mmdet3d')
    cfg = Config.fromfile(str(REPO / 'configs' / '_base_' / 'datasets' / 'talk2radar.py'))
    ds_cfg = copy.deepcopy(
        cfg.val_dataloader.dataset if test_mode else cfg.train_dataloader.dataset
    )
    ds_cfg.update(ann_file=ann, data_root=str(ctx.root) if data_root == 'given' else data_root)
    ds = DATASETS.build(ds_cfg)
    return ds[index] if index is not None else ds


def run_metric(ctx: Ctx, ann: Optional[str] = None, indices=(0, 1), **kwargs):
    from t2r_plugin.evaluation.metrics import Talk2RadarMetric

    metric = Talk2RadarMetric(ann_file=ann or ctx.ann, **kwargs)
    metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
    metric.process({}, metric_samples(indices))
    return metric.compute_metrics(metric.results)


def label_folders(ctx: Ctx, gt_lines=(CAR,), pred_lines=(CAR + ' 0.9',)):
    gt, pred = ctx.tmp / 'gt', ctx.tmp / 'pred'
    for folder, lines in ((gt, gt_lines), (pred, pred_lines)):
        folder.mkdir(exist_ok=True)
        (folder / '00001.txt').write_text(''.join(line + '\n' for line in lines))
    return gt, pred


def unwritable() -> Optional[Path]:
    """A path no file can be created in, even by root (``/sys``), if this machine has one."""
    try:
        tempfile.NamedTemporaryFile(dir='/sys').close()
    except OSError:
        return Path('/sys/t2r-probe')
    return None


def infer_args(ctx: Ctx, *extra, checkpoint='full', points=None, prompt='the car on the left'):
    ckpt = ctx.checkpoints.get(checkpoint, checkpoint)
    pts = points or (ctx.training / 'velodyne' / (ctx.split_ids('train')[0] + '.bin'))
    return ['infer', ctx.config, ckpt, '--points', pts, '--prompt', prompt, *extra]


def judge(probe_case: Case, ctx: Ctx) -> None:
    """Run one case, record its outcome for the summary, and assert the expected verdict."""
    obs = probe_case.run(ctx)
    klass, detail = classify(probe_case, obs, ctx)
    expected = 'clear error' if probe_case.expect == 'error' else 'documented fallback'
    PROBE_OUTCOMES.append(
        dict(
            surface=probe_case.surface,
            case=probe_case.name,
            outcome=klass,
            verdict=verdict_of(klass, detail),
            detail=detail[:300],
        )
    )
    assert klass == expected, f'{probe_case.surface} / {probe_case.name}: {klass}: {detail}'
