"""mmdet3d's data preprocessor for several point sensors, each voxelized with its own grid.

mmdet3d 1.4's ``Det3DDataPreprocessor`` keeps only ``inputs['points']`` and ``['img']`` of a
batch and voxelizes ``points`` with one voxel layer; any other input key is dropped. A
multi-sensor batch carries the reference sensor's clouds in ``points`` (so everything that
reads ``points`` keeps working) and each other sensor's in ``points_<sensor>`` (packed by
:class:`~t2r_plugin.datasets.transforms.multi_sensor.PackMultiSensorInputs`). This subclass
runs the stock processing on ``points`` and, for every ``points_<sensor>``, moves the clouds
to the device and voxelizes them with ``sensor_voxel_layers[<sensor>]`` into
``voxels_<sensor>`` (hard voxelization: ``voxels``, ``num_points``, ``coors`` with the sample
index first, ``voxel_centers``). An empty cloud (absent sensor, or no return) gives no voxel
for its sample.
"""

from __future__ import annotations

from typing import Dict, List, Optional

import torch
import torch.nn.functional as F
from mmdet3d.models.data_preprocessors import Det3DDataPreprocessor
from mmdet3d.models.data_preprocessors.voxelize import VoxelizationByGridShape
from mmdet3d.registry import MODELS
from torch import Tensor

POINTS_PREFIX = 'points_'


@MODELS.register_module()
class MultiSensorDataPreprocessor(Det3DDataPreprocessor):
    """``Det3DDataPreprocessor`` plus ``points_<sensor>`` inputs voxelized per sensor.

    Args:
        sensor_voxel_layers: ``{sensor: voxel_layer}`` (the keys of mmdet3d's
            ``voxel_layer``: ``max_num_points``, ``point_cloud_range``, ``voxel_size``,
            ``max_voxels``) of every non-reference sensor; the grid must give the same BEV
            map size as the reference's after the sensor's middle encoder.
        **kwargs: ``Det3DDataPreprocessor``'s arguments (``voxel=True`` with ``voxel_type``
            ``'hard'`` and the reference sensor's ``voxel_layer``).
    """

    def __init__(self, sensor_voxel_layers: Optional[Dict[str, dict]] = None, **kwargs) -> None:
        super().__init__(**kwargs)
        if sensor_voxel_layers and not (self.voxel and self.voxel_type == 'hard'):
            raise ValueError(
                'MultiSensorDataPreprocessor: sensor_voxel_layers need voxel=True and '
                f'voxel_type="hard" (got voxel={self.voxel}, voxel_type={self.voxel_type!r})'
            )
        self.sensor_voxel_layers = torch.nn.ModuleDict(
            {s: VoxelizationByGridShape(**cfg) for s, cfg in (sensor_voxel_layers or {}).items()}
        )

    def simple_process(self, data: dict, training: bool = False) -> dict:
        """The stock processing of ``points`` / ``img``, then every ``points_<sensor>``.

        Raises:
            ValueError: A ``points_<sensor>`` input without a voxel layer (when voxelizing),
                or not one cloud per sample.
        """
        inputs = data['inputs']
        extra = {k: v for k, v in inputs.items() if k.startswith(POINTS_PREFIX)}
        rest = {k: v for k, v in inputs.items() if k not in extra}
        out = super().simple_process({**data, 'inputs': rest}, training)
        batch = len(data['data_samples']) if data.get('data_samples') is not None else None
        for key, clouds in extra.items():
            sensor = key[len(POINTS_PREFIX) :]
            clouds = list(self.cast_data(list(clouds)))
            if batch is not None and len(clouds) != batch:
                raise ValueError(
                    f'MultiSensorDataPreprocessor: {key} has {len(clouds)} clouds for {batch} '
                    f'samples'
                )
            out['inputs'][key] = clouds
            if not self.voxel:
                continue
            if sensor not in self.sensor_voxel_layers:
                raise ValueError(
                    f'MultiSensorDataPreprocessor: the batch has {key} but sensor_voxel_layers '
                    f'has no {sensor!r} (it has {sorted(self.sensor_voxel_layers)})'
                )
            out['inputs']['voxels_' + sensor] = self.voxelize_sensor(sensor, clouds)
        return out

    def voxelize_sensor(self, sensor: str, clouds: List[Tensor]) -> Dict[str, Tensor]:
        """Hard voxelization of one sensor's clouds with its own voxel layer.

        Args:
            sensor: The sensor (a key of ``sensor_voxel_layers``).
            clouds: B clouds ``(N_b, F)``; empty ones give no voxel.

        Returns:
            ``voxels`` (M, max_num_points, F), ``num_points`` (M,), ``coors`` (M, 4) as
            (sample, z, y, x), ``voxel_centers`` (M, 3) in metres.
        """
        layer = self.sensor_voxel_layers[sensor]
        voxels, coors, num_points, centers = [], [], [], []
        size = torch.tensor(layer.voxel_size, dtype=torch.float32)
        origin = torch.tensor(layer.point_cloud_range[:3], dtype=torch.float32)
        for i, cloud in enumerate(clouds):
            res_voxels, res_coors, res_num = layer(cloud)
            voxels.append(res_voxels)
            coors.append(F.pad(res_coors, (1, 0), mode='constant', value=i))
            num_points.append(res_num)
            centers.append(
                (res_coors[:, [2, 1, 0]] + 0.5) * size.to(cloud.device) + origin.to(cloud.device)
            )
        return dict(
            voxels=torch.cat(voxels),
            coors=torch.cat(coors),
            num_points=torch.cat(num_points),
            voxel_centers=torch.cat(centers),
        )
