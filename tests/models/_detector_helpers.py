"""Shared helpers for the text-conditioned detector tests: small crops of stock configs and
synthetic frames with real prompts.

Why the crop: the stock KITTI / nuScenes ranges give BEV grids of 432 x 496 to 1024 x 1024
cells (sparse grids of 41 x 1600 x 1408 for SECOND), which cost tens of seconds per training
step on two CPU cores. `crop_point_cloud_range` keeps every module, voxel size, channel count
and code path of the stock config and only shrinks the range, then re-derives every quantity
that depends on it (pillar-scatter and sparse-encoder grid shapes, CenterHead grid size and
pc_range, anchor ranges), so the model stays consistent.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Sequence, Tuple

import torch
from mmdet3d.structures import Det3DDataSample, LiDARInstance3DBoxes
from mmengine.config import Config, ConfigDict
from mmengine.structures import InstanceData

REPO = Path(__file__).resolve().parents[2]
TEXT_CONFIGS = {
    'pointpillars': 'configs/text_conditioned/'
                    'pointpillars_hv_secfpn_text-ggf_8xb6-160e_kitti-3d-3class.py',
    'second': 'configs/text_conditioned/second_hv_secfpn_text-ggf_8xb6-80e_kitti-3d-3class.py',
    'centerpoint_pillar': 'configs/text_conditioned/'
                          'centerpoint_pillar02_second_secfpn_text-ggf_8xb4-cyclic-20e_nus-3d.py',
    'centerpoint_voxel': 'configs/text_conditioned/'
                         'centerpoint_voxel01_second_secfpn_text-ggf_8xb4-cyclic-20e_nus-3d.py',
}
# Crops (x0, y0, x1, y1); z stays stock. Sizes are multiples of voxel * 8 (backbone strides).
CROPS = {
    'pointpillars': (0.0, -5.12, 10.24, 5.12),  # 64 x 64 pillars
    'second': (0.0, -3.2, 6.4, 3.2),  # 128 x 128 x 41 voxels
    'centerpoint_pillar': (-6.4, -6.4, 6.4, 6.4),  # 64 x 64 pillars
    'centerpoint_voxel': (-6.4, -6.4, 6.4, 6.4),  # 128 x 128 x 41 voxels
}
# Car class index and box code size (nuScenes boxes carry a velocity).
CAR_LABEL = {'pointpillars': 2, 'second': 2, 'centerpoint_pillar': 0, 'centerpoint_voxel': 0}
BOX_DIM = {'pointpillars': 7, 'second': 7, 'centerpoint_pillar': 9, 'centerpoint_voxel': 9}
PROMPTS = [
    'the car on the left moving away from us',
    'a pedestrian about 10 meters ahead standing still',
    'the cyclist approaching on the right at 4 m/s',
]


def load_config(name: str) -> Config:
    return Config.fromfile(str(REPO / TEXT_CONFIGS[name]))


def _grid(pcr: Sequence[float], voxel: Sequence[float]) -> Tuple[int, int, int]:
    return tuple(int(round((pcr[i + 3] - pcr[i]) / voxel[i])) for i in range(3))


def crop_point_cloud_range(model: ConfigDict, crop: Tuple[float, float, float, float],
                           fast_test: bool = False) -> List[float]:
    """Shrink the x/y range of a stock model config in place (see the module docstring).

    Args:
        model: ``cfg.model`` of a text-conditioned stock config.
        crop: New (x0, y0, x1, y1) in metres.
        fast_test: Also lower test-time score thresholds to 0 so that an untrained model
            outputs boxes to compare.

    Returns:
        The new point-cloud range.
    """
    vl = model.data_preprocessor.voxel_layer
    voxel = list(vl.voxel_size)
    old = list(vl.get('point_cloud_range') or model.train_cfg.pts.point_cloud_range)
    pcr = [crop[0], crop[1], old[2], crop[2], crop[3], old[5]]
    nx, ny, nz = _grid(pcr, voxel)
    vl.point_cloud_range = pcr
    for key in ('voxel_encoder', 'pts_voxel_encoder'):
        if key in model and 'point_cloud_range' in model[key]:
            model[key].point_cloud_range = pcr
    for key in ('middle_encoder', 'pts_middle_encoder'):
        if key not in model:
            continue
        enc = model[key]
        if enc.type == 'PointPillarsScatter':
            enc.output_shape = [ny, nx]
        elif enc.type == 'SparseEncoder':
            enc.sparse_shape = [nz + 1, ny, nx]
    head = model.get('bbox_head') or model.get('pts_bbox_head')
    if 'anchor_generator' in head:
        head.anchor_generator.ranges = [[pcr[0], pcr[1], r[2], pcr[3], pcr[4], r[5]]
                                        for r in head.anchor_generator.ranges]
    if 'bbox_coder' in head and 'pc_range' in head.bbox_coder:
        head.bbox_coder.pc_range = pcr[:2]
        # CenterPoint's top-k cannot ask for more centres than the cropped heatmap has.
        head.bbox_coder.max_num = 100
    if 'pts' in model.get('train_cfg', {}):
        model.train_cfg.pts.point_cloud_range = pcr
        model.train_cfg.pts.grid_size = [nx, ny, nz]
    if 'pts' in model.get('test_cfg', {}):
        model.test_cfg.pts.pc_range = pcr[:2]
    if fast_test:
        if 'pts' in model.test_cfg:
            model.test_cfg.pts.score_threshold = 0.0
            head.bbox_coder.score_threshold = 0.0
        else:
            model.test_cfg.score_thr = 0.0
    return pcr


def num_point_features(model: ConfigDict) -> int:
    enc = model.get('voxel_encoder') or model.get('pts_voxel_encoder')
    if enc.type == 'PillarFeatureNet':
        return enc.in_channels
    mid = model.get('middle_encoder') or model.get('pts_middle_encoder')
    return mid.in_channels


def synthetic_frame(pcr: Sequence[float], num_feats: int, prompt: str, seed: int = 0,
                    label: int = 0, box_dim: int = 7,
                    num_points: int = 800) -> Tuple[torch.Tensor, Det3DDataSample]:
    """Random points in the range plus a dense cluster on one ground-truth car box
    (``box_dim`` 9 adds a velocity)."""
    gen = torch.Generator().manual_seed(seed)
    lo, hi = torch.tensor(pcr[:3]), torch.tensor(pcr[3:])
    pts = torch.rand(num_points, 3, generator=gen) * (hi - lo) + lo
    centre = torch.tensor([(pcr[0] + pcr[3]) / 2, (pcr[1] + pcr[4]) / 2, -1.6])
    size = torch.tensor([4.0, 1.8, 1.6])
    cluster = centre + (torch.rand(200, 3, generator=gen) - 0.5) * size
    cluster[:, 2] += size[2] / 2  # boxes are bottom-centred
    xyz = torch.cat([pts, cluster])
    points = torch.cat([xyz, torch.rand(xyz.shape[0], num_feats - 3, generator=gen)], dim=1)
    sample = Det3DDataSample()
    gt = InstanceData()
    box = torch.cat([centre, size, torch.tensor([0.3, 1.0, 0.0])[:box_dim - 6]])
    gt.bboxes_3d = LiDARInstance3DBoxes(box[None], box_dim=box_dim)
    gt.labels_3d = torch.tensor([label])
    sample.gt_instances_3d = gt
    sample.set_metainfo(dict(box_type_3d=LiDARInstance3DBoxes, sample_idx=seed, prompt=prompt,
                             prompt_id=f'{seed:05d}_0'))
    return points, sample


def assert_same_detections(got, want, score_atol: float = 1e-5, box_rtol: float = 1e-4,
                           box_atol: float = 1e-4) -> None:
    """Two `pred_instances_3d` hold the same detections, in any order.

    A batched and a single convolution differ by float rounding, which may swap detections
    of (nearly) equal scores; each detection of ``got`` is matched one to one with an unused
    detection of ``want`` of the same label, score and box.
    """
    assert len(got.scores_3d) == len(want.scores_3d)
    boxes_w = want.bboxes_3d.tensor
    free = torch.ones(len(want.scores_3d), dtype=torch.bool)
    for label, score, box in zip(got.labels_3d, got.scores_3d, got.bboxes_3d.tensor):
        close = (box - boxes_w).abs() <= box_atol + box_rtol * boxes_w.abs()
        match = (free & (want.labels_3d == label)
                 & ((want.scores_3d - score).abs() <= score_atol) & close.all(dim=1))
        assert match.any(), f'no match for label {int(label)} score {float(score):.6f} {box}'
        free[int(match.nonzero()[0])] = False
