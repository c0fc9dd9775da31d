"""Config helpers for CPU tests: loading, reading model sizes, shrinking grids, short runs.

:func:`load_config`, :func:`model_point_features`, :func:`write_inheriting_config`, grid
shrinking (:func:`crop_point_cloud_range`, :func:`shrink_point_cloud_range`,
:func:`set_pillar_size`) and :func:`short_run` (a few training iterations of a config).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, List, Sequence, Tuple, Union

if TYPE_CHECKING:  # pragma: no cover
    import torch
    from mmengine.config import Config, ConfigDict


# --------------------------------------------------------------------------------------------
# configs


def load_config(path: Union[str, Path]) -> 'Config':
    """``mmengine.Config`` of a config file (``_base_`` and ``mmdet3d::`` bases resolved)."""
    from mmengine.config import Config

    return Config.fromfile(str(path))


def model_point_features(model_cfg: 'ConfigDict') -> int:
    """Features per point that a detector config's voxel encoder takes.

    KITTI LiDAR 4, nuScenes LiDAR 5, Talk2Radar radar 7.
    """
    enc = model_cfg.get('voxel_encoder') or model_cfg.get('pts_voxel_encoder')
    if enc.type == 'PillarFeatureNet':
        return enc.in_channels
    mid = model_cfg.get('middle_encoder') or model_cfg.get('pts_middle_encoder')
    return mid.in_channels


def point_cloud_range(model_cfg: 'ConfigDict') -> List[float]:
    """The voxelizer's (x0, y0, z0, x1, y1, z1) of a detector config, in metres."""
    return list(model_cfg.data_preprocessor.voxel_layer.point_cloud_range)


def box_code_size(model_cfg: 'ConfigDict') -> int:
    """Box parameters the head regresses: 7, or 9 with a velocity."""
    head = model_cfg.get('bbox_head', model_cfg.get('pts_bbox_head'))
    return head.get('bbox_coder', {}).get('code_size', 7)


def write_inheriting_config(directory: Union[str, Path], stock: str, extra: str = '') -> Path:
    """Write ``<directory>/inherit.py``, a user config inheriting ``mmdet3d::<stock>``.

    The config loads the plugin (``custom_imports``); ``extra`` config lines follow.
    """
    cfg_file = Path(directory) / 'inherit.py'
    cfg_file.write_text(
        f"_base_ = ['mmdet3d::{stock}']\n"
        "custom_imports = dict(imports=['t2r_plugin'], allow_failed_imports=False)\n" + extra
    )
    return cfg_file


def backbone_of(model: 'torch.nn.Module') -> 'torch.nn.Module':
    """The point backbone of a single-stage or multi-modality mmdet3d detector."""
    return model.backbone if hasattr(model, 'backbone') else model.pts_backbone


def _in_process_loaders(cfg: 'Config', batch_size: int) -> None:
    """No loader workers (data loaded in the test's process) and the training batch size."""
    for key in ('train_dataloader', 'val_dataloader', 'test_dataloader'):
        cfg[key].update(num_workers=0, persistent_workers=False)
    cfg.train_dataloader.batch_size = batch_size


def short_run(
    cfg: 'Config', data_root: str, work_dir: str, iters: int, batch_size: int = 2
) -> 'Config':
    """Make a training config a short CPU run on a test set, in place.

    ``iters`` training iterations of ``batch_size`` samples with no validation during training
    (``runner.test()`` or ``runner.val()`` evaluate afterwards), no learning-rate schedule, no
    data-loading workers, a checkpoint only at the end, a log line per iteration.

    Args:
        cfg: The loaded config (``data_root`` goes through ``Talk2RadarRunner``).
        data_root: The test set's root.
        work_dir: Where the run writes.
        iters: Training iterations.
        batch_size: Training batch size.

    Returns:
        ``cfg``.
    """
    cfg.data_root = data_root
    _in_process_loaders(cfg, batch_size)
    # IterBasedTrainLoop validates after its last iteration whatever val_interval is; val_begin
    # past the end is what turns that off
    cfg.train_cfg = dict(
        type='IterBasedTrainLoop', max_iters=iters, val_interval=iters + 1000, val_begin=iters + 1
    )
    cfg.param_scheduler = []
    cfg.default_hooks.checkpoint = dict(type='CheckpointHook', interval=iters + 1000)
    cfg.default_hooks.visualization = dict(type='Det3DVisualizationHook')
    cfg.log_processor = dict(type='LogProcessor', window_size=1, by_epoch=False)
    cfg.work_dir = str(work_dir)
    return cfg


def train_and_validate_briefly(
    cfg: 'Config', work_dir: Union[str, Path], name: str, iters: int = 2, batch_size: int = 2
):
    """Train a config as shipped for ``iters`` iterations and validate once, on one thread.

    Unlike :func:`short_run`, the config keeps its data root, schedule types, evaluator and
    ``runner_type``; only the loop length (the training loop validates after its last
    iteration), the batch size, the loader workers (none) and the pictures (not drawn) change.

    Args:
        cfg: The loaded config, ``data_root`` already pointed at the test set.
        work_dir: Where the run writes.
        name: The run's ``experiment_name`` prefix (a unique suffix is added, so that runs
            of one test session do not share mmengine's logger).
        iters: Training iterations.
        batch_size: Training batch size.

    Returns:
        The trained ``Runner`` (its message hub holds ``train/loss`` and ``val/<metric>``).
    """
    import uuid

    from mmengine.registry import RUNNERS

    import t2r_plugin.registration  # noqa: F401

    from .reference import single_thread

    cfg.work_dir = str(work_dir)
    cfg.experiment_name = f'{name}_{uuid.uuid4().hex[:8]}'
    cfg.train_cfg = dict(type='IterBasedTrainLoop', max_iters=iters, val_interval=iters)
    _in_process_loaders(cfg, batch_size)
    cfg.default_hooks.visualization = dict(type='Det3DVisualizationHook', draw=False)
    if cfg.get('visualizer') is not None:
        cfg.visualizer.pop('name', None)  # one visualizer instance name per process
    with single_thread():
        runner = RUNNERS.build(cfg)
        runner.train()
    return runner


def _grid(pcr: Sequence[float], voxel: Sequence[float]) -> Tuple[int, int, int]:
    return tuple(int(round((pcr[i + 3] - pcr[i]) / voxel[i])) for i in range(3))


def crop_point_cloud_range(
    model_cfg: 'ConfigDict', crop: Sequence[float], fast_test: bool = False
) -> List[float]:
    """Shrink the x/y range of a detector config in place, for CPU tests.

    Stock KITTI / nuScenes ranges give BEV grids of 432 x 496 to 1440 x 1440 cells, tens of
    seconds per training step on two CPU cores. The crop keeps every module, voxel size,
    channel count and code path, and re-derives what depends on the range: the pillar
    scatter's and sparse encoder's grid shapes, anchor ranges, CenterPoint's grid size and
    ``pc_range``.

    Args:
        model_cfg: ``cfg.model`` of a voxel / pillar detector (plain or ``pts_`` keys).
        crop: New (x0, y0, x1, y1) in metres; sizes should be multiples of voxel size x 8
            (the backbone strides). z stays as it is.
        fast_test: Also lower the test-time score thresholds to 0, so that an untrained model
            outputs boxes to compare.

    Returns:
        The new point-cloud range (x0, y0, z0, x1, y1, z1).
    """
    vl = model_cfg.data_preprocessor.voxel_layer
    voxel = list(vl.voxel_size)
    old = list(vl.get('point_cloud_range') or model_cfg.train_cfg.pts.point_cloud_range)
    pcr = [crop[0], crop[1], old[2], crop[2], crop[3], old[5]]
    nx, ny, nz = _grid(pcr, voxel)
    vl.point_cloud_range = pcr
    for key in ('voxel_encoder', 'pts_voxel_encoder'):
        if key in model_cfg and 'point_cloud_range' in model_cfg[key]:
            model_cfg[key].point_cloud_range = pcr
    for key in ('middle_encoder', 'pts_middle_encoder'):
        if key not in model_cfg:
            continue
        enc = model_cfg[key]
        if enc.type == 'PointPillarsScatter':
            enc.output_shape = [ny, nx]
        elif enc.type == 'SparseEncoder':
            enc.sparse_shape = [nz + 1, ny, nx]
    head = model_cfg.get('bbox_head') or model_cfg.get('pts_bbox_head')
    if 'anchor_generator' in head:
        head.anchor_generator.ranges = [
            [pcr[0], pcr[1], r[2], pcr[3], pcr[4], r[5]] for r in head.anchor_generator.ranges
        ]
    if 'bbox_coder' in head and 'pc_range' in head.bbox_coder:
        head.bbox_coder.pc_range = pcr[:2]
        # CenterPoint's top-k cannot ask for more centres than the cropped heatmap has.
        head.bbox_coder.max_num = 100
    if 'pts' in model_cfg.get('train_cfg', {}):
        model_cfg.train_cfg.pts.point_cloud_range = pcr
        model_cfg.train_cfg.pts.grid_size = [nx, ny, nz]
    if 'pts' in model_cfg.get('test_cfg', {}):
        model_cfg.test_cfg.pts.pc_range = pcr[:2]
    if fast_test:
        if 'pts' in model_cfg.test_cfg:
            model_cfg.test_cfg.pts.score_threshold = 0.0
            head.bbox_coder.score_threshold = 0.0
        else:
            model_cfg.test_cfg.score_thr = 0.0
    return pcr


def shrink_point_cloud_range(model_cfg: 'ConfigDict', factor: int) -> List[float]:
    """Divide the x/y range of a detector config by ``factor`` in place.

    The voxel size stays; see :func:`crop_point_cloud_range` for what is re-derived. Choose
    ``factor`` so that every stride's feature map stays even.

    Returns:
        The new point-cloud range.
    """
    pcr = point_cloud_range(model_cfg)
    return crop_point_cloud_range(
        model_cfg, [pcr[0] / factor, pcr[1] / factor, pcr[3] / factor, pcr[4] / factor]
    )


def set_pillar_size(model_cfg: 'ConfigDict', pillar: float) -> 'ConfigDict':
    """Set the pillar size of a PointPillars-style config in place.

    Pillars become ``pillar`` x ``pillar`` m (same range and pillar height), and the scatter
    grid is derived from them: coarser pillars for CPU tests.

    Raises:
        ValueError: The grid does not divide by the backbone strides (8).
    """
    vl = model_cfg.data_preprocessor.voxel_layer
    pcr = [float(v) for v in vl.point_cloud_range]
    voxel_size = [pillar, pillar, float(vl.voxel_size[2])]
    nx, ny, _ = _grid(pcr, voxel_size)
    if nx % 8 or ny % 8:
        raise ValueError(f'a {nx} x {ny} grid does not divide by the backbone strides (8)')
    vl.voxel_size = voxel_size
    model_cfg.voxel_encoder.voxel_size = voxel_size
    model_cfg.middle_encoder.output_shape = [ny, nx]
    return model_cfg
