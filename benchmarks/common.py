"""Shared helpers of the benchmark scripts: device choice, machine/versions, timing, JSON.

Timing follows one rule everywhere: the compared variants take turns within each repetition
(so load from other processes on a shared machine hits them alike) and the figure reported is
the median over repetitions, after one untimed warm-up call of each.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, Dict, Hashable, List, Optional, Tuple

import torch

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / 'results'

if str(ROOT) not in sys.path:  # run from a source checkout without installing
    sys.path.insert(0, str(ROOT))


def default_device() -> str:
    """``'cuda'`` when a GPU is visible, else ``'cpu'``."""
    return 'cuda' if torch.cuda.is_available() else 'cpu'


def sync(device: str) -> None:
    """Wait for queued GPU work, so that wall time covers it."""
    if str(device).startswith('cuda'):
        torch.cuda.synchronize()


def machine_info(device: str) -> Dict[str, object]:
    """Platform, CPU count, thread count, load, library versions and the GPU (if used)."""
    info = {
        'platform': platform.platform(),
        'processor': platform.processor() or platform.machine(),
        'cpu_count': os.cpu_count(),
        'torch_threads': torch.get_num_threads(),
        'python': platform.python_version(),
        'torch': torch.__version__,
        'device': device,
    }
    if hasattr(os, 'getloadavg'):
        # Other work on the machine inflates CPU timings; record it.
        info['load_average_1m'] = os.getloadavg()[0]
    try:
        import mmcv

        info['mmcv'] = mmcv.__version__
    except ImportError:
        info['mmcv'] = None
    if str(device).startswith('cuda'):
        info['gpu'] = torch.cuda.get_device_name()
        info['cuda'] = torch.version.cuda
    return info


def stack_versions() -> Dict[str, Optional[str]]:
    """Versions of the OpenMMLab stack (None where a package is missing)."""
    out: Dict[str, Optional[str]] = {}
    for name in ('mmengine', 'mmdet', 'mmdet3d', 'transformers', 'numpy'):
        try:
            out[name] = __import__(name).__version__
        except ImportError:
            out[name] = None
    return out


def time_interleaved(
    calls: Dict[Hashable, Callable[[], None]], device: str, reps: int, warmup: int = 1
) -> Dict[Hashable, List[float]]:
    """Seconds per call of each entry: ``reps`` rounds that run every call once in turn."""
    for _ in range(warmup):  # allocator, kernels, caches, lazy imports
        for call in calls.values():
            call()
    sync(device)
    times: Dict[Hashable, List[float]] = {key: [] for key in calls}
    for _ in range(reps):
        for key, call in calls.items():
            start = time.perf_counter()
            call()
            sync(device)
            times[key].append(time.perf_counter() - start)
    return times


def medians(times: Dict[Hashable, List[float]]) -> Dict[Hashable, float]:
    """Median of each entry's repetitions."""
    return {key: statistics.median(v) for key, v in times.items()}


def run_stamp() -> Dict[str, str]:
    """When and how this run was made: ``measured_at`` (UTC) and ``command`` (as typed)."""
    script = Path(sys.argv[0])
    name = f'benchmarks/{script.name}' if script.suffix == '.py' else script.name
    return dict(
        measured_at=time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime()),
        command=' '.join([name, *sys.argv[1:]]),
    )


def write_json(name: str, result: Dict[str, object], out_dir: Optional[Path] = None) -> Path:
    """Write ``result`` to ``<out_dir>/<name>.json`` (default benchmarks/results/).

    ``measured_at`` and ``command`` (:func:`run_stamp`) are added unless ``result`` has them;
    ``benchmarks/readme_table.py`` reads them.
    """
    out_dir = Path(out_dir) if out_dir is not None else RESULTS
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f'{name}.json'
    path.write_text(json.dumps({**run_stamp(), **result}, indent=2, default=str))
    return path


# ---------------------------------------------------------------------- synthetic data
SENSOR = 'radar_5frames'
LIDAR = 'lidar'
#: Folder (under the data root) of the radar + LiDAR infos, as the multi-sensor configs name it.
MULTI_SENSOR_INFOS = 'lidar-radar5'


def trained_run(run_dir: str) -> Tuple[str, str]:
    """``(config, checkpoint)`` of a trained run folder: its one ``*.py`` and its latest
    ``iter_N.pth`` (by N: ``iter_1000`` after ``iter_400``)."""
    import glob
    import re

    configs = glob.glob(os.path.join(run_dir, '*.py'))
    ckpts = glob.glob(os.path.join(run_dir, 'iter_*.pth'))
    ckpts = [c for c in ckpts if re.fullmatch(r'iter_\d+\.pth', os.path.basename(c))]
    if len(configs) != 1 or not ckpts:
        raise SystemExit(f'{run_dir}: expected one config (*.py) and a checkpoint (iter_N.pth)')
    return configs[0], max(ckpts, key=lambda c: int(os.path.basename(c)[5:-4]))


def work_folder(work_dir: Optional[str]):
    """``(folder, tmp)``: ``work_dir`` made absolute, or a new temporary folder and its
    ``TemporaryDirectory`` (to clean up; None for a given ``work_dir``)."""
    import tempfile

    if work_dir is None:
        tmp = tempfile.TemporaryDirectory()
        return tmp.name, tmp
    return os.path.abspath(work_dir), None


def make_synthetic_set(
    root: str,
    frames: int,
    seed: int = 0,
    prompts_per_frame: int = 3,
    prompt_sampling: str = 'random',
    lidar: bool = False,
) -> dict:
    """Write a synthetic Talk2Radar set under ``root`` and its info files (``t2r synth`` +
    ``t2r create-data``, as the tests do); returns the generator's summary.

    ``lidar``: also the LiDAR folder of the same scenes, its own infos (``<root>/lidar/``) and
    the two-sensor infos (``t2r create-data --sensors radar_5frames,lidar``, boxes in the
    LiDAR frame) under ``<root>/`` + `MULTI_SENSOR_INFOS`.
    """
    from t2r_plugin.testing import write_synthetic_set

    summary = write_synthetic_set(
        root,
        frames,
        seed=seed,
        sensor=SENSOR,
        prompts_per_frame=prompts_per_frame,
        prompt_sampling=prompt_sampling,
        sensors=[LIDAR] if lidar else None,
    ).summary
    if lidar:
        from t2r_plugin.datasets.multi_sensor_converter import create_multi_sensor_info_files
        from t2r_plugin.datasets.vod_converter import create_info_files

        quiet = dict(log=lambda message: None)
        create_info_files(root, LIDAR, os.path.join(root, LIDAR), **quiet)
        create_multi_sensor_info_files(
            root, [SENSOR, LIDAR], os.path.join(root, MULTI_SENSOR_INFOS), **quiet
        )
    return summary


def build_split(cfg, root: str, split: str, loader: str, info_dir: str = SENSOR):
    """The ``loader`` dataloader's dataset of ``cfg`` pointed at split ``split`` of ``root``
    (the infos in ``<root>/<info_dir>/``)."""
    import copy

    from mmdet3d.registry import DATASETS

    ds_cfg = copy.deepcopy(cfg[loader].dataset)
    ds_cfg.pop('indices', None)
    ds_cfg.data_root = root
    ds_cfg.ann_file = f'{info_dir}/talk2radar_infos_{split}.pkl'
    return DATASETS.build(ds_cfg)


def collate(dataset, indices) -> dict:
    """A data-loader batch (``inputs``, ``data_samples``) of the given dataset items."""
    from mmengine.dataset import pseudo_collate

    return pseudo_collate([dataset[i] for i in indices])


# ---------------------------------------------------------------------- model options
HEAD_DCN_CHOICES = ('auto', 'DCN', 'DCNTorch')
HEAD_DCN_HELP = (
    "the CenterPoint separate head's deformable conv: mmcv's DCN kernel or "
    'DCNTorch (the same layer and parameters, PyTorch sampling); auto: DCN on '
    "CUDA, DCNTorch on CPU, where mmcv's kernel is ~7x slower (head_dcn.py)"
)


def resolve_head_dcn(head_dcn: str, device: str) -> str:
    """``'auto'`` -> ``'DCN'`` on CUDA, ``'DCNTorch'`` elsewhere; other values unchanged."""
    if head_dcn != 'auto':
        return head_dcn
    return 'DCN' if str(device).startswith('cuda') else 'DCNTorch'


def apply_head_dcn(model_cfg, head_dcn: str, device: str) -> Optional[str]:
    """Set the conv type of a ``DCNSeparateHead`` in ``model_cfg`` (in place).

    Returns the type used (``auto`` resolved for ``device``), or None when the head has no
    deformable conv.
    """
    dcn = model_cfg.get('pts_bbox_head', {}).get('separate_head', {}).get('dcn_config')
    if dcn is None:
        return None
    dcn['type'] = resolve_head_dcn(head_dcn, device)
    return dcn['type']
