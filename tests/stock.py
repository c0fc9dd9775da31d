"""Helpers shared by tests that run stock mmdet3d detectors on synthetic input."""
from __future__ import annotations

from pathlib import Path
from typing import Any, List, Tuple

import torch
from mmdet3d.structures import Det3DDataSample, LiDARInstance3DBoxes
from mmengine.config import Config, ConfigDict
from mmengine.structures import InstanceData

STOCK_CONFIGS = {
    'pointpillars': 'pointpillars/pointpillars_hv_secfpn_8xb6-160e_kitti-3d-3class.py',
    'second': 'second/second_hv_secfpn_8xb6-80e_kitti-3d-3class.py',
    'centerpoint_pillar':
        'centerpoint/centerpoint_pillar02_second_secfpn_head-dcn_8xb4-cyclic-20e_nus-3d.py',
    'centerpoint_voxel':
        'centerpoint/centerpoint_voxel0075_second_secfpn_head-dcn-circlenms_8xb4-cyclic-20e_nus-3d.py',
}


def load_config(path: Path | str) -> Config:
    return Config.fromfile(str(path))


def write_inheriting_config(tmp_path: Path, stock: str, extra: str = '') -> Path:
    """A user config that inherits ``mmdet3d::<stock>`` and loads the plugin."""
    cfg_file = tmp_path / 'inherit.py'
    cfg_file.write_text(
        f"_base_ = ['mmdet3d::{stock}']\n"
        "custom_imports = dict(imports=['t2r_plugin'], allow_failed_imports=False)\n" + extra)
    return cfg_file


def point_cloud_range(model_cfg: ConfigDict) -> List[float]:
    return list(model_cfg.data_preprocessor.voxel_layer.point_cloud_range)


def shrink_bev_range(model_cfg: ConfigDict, factor: int) -> ConfigDict:
    """Shrink an anchor-free detector's BEV range (and grids) by ``factor``, same voxel size.

    nuScenes CenterPoint covers 102.4 m x 102.4 m (up to 1440 x 1440 cells); on 2 CPU cores a
    training step there takes minutes. The architecture is untouched: only the ranges and the
    grid shapes derived from them are divided. Not for anchor heads (their anchor ranges would
    need the same treatment).
    """

    def shrink(key: str, value: Any) -> Any:
        if key in ('point_cloud_range', 'pc_range') and isinstance(value, list):
            if len(value) == 6:
                return [v / factor for v in value[:2]] + [value[2]] + \
                    [v / factor for v in value[3:5]] + [value[5]]
            return [v / factor for v in value]
        if key == 'grid_size':
            return [value[0] // factor, value[1] // factor] + list(value[2:])
        if key == 'sparse_shape':  # (z, y, x)
            return [value[0], value[1] // factor, value[2] // factor]
        if key == 'output_shape':  # (y, x)
            return [value[0] // factor, value[1] // factor]
        return walk(value)

    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            return type(node)({k: shrink(k, v) for k, v in node.items()})
        if isinstance(node, (list, tuple)):
            return type(node)(walk(v) for v in node)
        return node

    return walk(model_cfg)


def num_point_features(cfg: Config) -> int:
    """Point features the config's own loader keeps (KITTI 4, nuScenes 5)."""
    loader = next(t for t in cfg.train_pipeline if t.type == 'LoadPointsFromFile')
    use_dim = loader.use_dim
    return use_dim if isinstance(use_dim, int) else len(use_dim)


def box_code_size(model_cfg: ConfigDict) -> int:
    head = model_cfg.get('bbox_head', model_cfg.get('pts_bbox_head'))
    return head.get('bbox_coder', {}).get('code_size', 7)


def synthetic_sample(pcr: List[float], num_feats: int, box_dim: int = 7,
                     num_points: int = 3000) -> Tuple[torch.Tensor, Det3DDataSample]:
    """Random points in ``pcr`` plus a dense cluster on one car box (label 0).

    ``box_dim`` 9 adds a (vx, vy) velocity, as nuScenes-trained heads regress it.
    """
    lo = torch.tensor(pcr[:3])
    hi = torch.tensor(pcr[3:])
    pts = torch.rand(num_points, 3) * (hi - lo) + lo
    centre = torch.tensor([(pcr[0] + pcr[3]) / 2 + 2.0, (pcr[1] + pcr[4]) / 2, -1.5])
    size = torch.tensor([4.0, 1.8, 1.6])
    cluster = centre + (torch.rand(400, 3) - 0.5) * size
    cluster[:, 2] += size[2] / 2  # boxes are bottom-centred
    xyz = torch.cat([pts, cluster])
    points = torch.cat([xyz, torch.rand(xyz.shape[0], num_feats - 3)], dim=1)
    sample = Det3DDataSample()
    gt = InstanceData()
    box = torch.cat([centre, size, torch.tensor([0.3, 1.0, 0.5])[:box_dim - 6]])
    gt.bboxes_3d = LiDARInstance3DBoxes(box[None], box_dim=box_dim)
    gt.labels_3d = torch.tensor([0])
    sample.gt_instances_3d = gt
    sample.set_metainfo(dict(box_type_3d=LiDARInstance3DBoxes, sample_idx=0))
    return points, sample


def backbone_of(model: torch.nn.Module) -> torch.nn.Module:
    return model.backbone if hasattr(model, 'backbone') else model.pts_backbone
