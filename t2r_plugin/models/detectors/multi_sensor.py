"""Several point sensors (4D radar, LiDAR) in one text-conditioned detector, by config.

Data flow (shapes of a T-RadarNet with a LiDAR branch)::

    points            (N_r, 7)  reference sensor (radar): the stock detector's own branch
    points_lidar      (N_l, 4)  every other sensor, one ``points_<sensor>`` input each
      -> voxelize     MultiSensorDataPreprocessor: ``voxels`` with the stock voxel layer,
                      ``voxels_<sensor>`` with each sensor's own (pillars or voxels)
      -> branches     reference: ``pts_voxel_encoder`` + ``pts_middle_encoder`` (stock names,
                      so a single-sensor checkpoint's branch loads); others:
                      ``sensor_branches.<sensor>.{voxel_encoder,middle_encoder}``; every
                      branch scatters to the same BEV grid -> (B, C_s, H, W) each
      -> sensor       ``sensor_fusion`` (models/sensor_fusion/, e.g. TextRoutedSensorFusion)
         fusion       with the (B, S) mask of the sensors present -> (B, C, H, W)
      -> backbone, text fusion (GGF hook), neck, head: the stock detector's, unchanged

A sensor is *present* in a sample when its branch has at least one voxel there: an absent
cloud (no ``points_<sensor>`` input, or an empty one), a cloud without a point in range and a
sensor dropped by ``sensor_dropout`` in training are all the same case, excluded exactly by the
fusion. The sensors each sample used are written to its ``metainfo['sensors_used']`` (in
``loss``, ``predict`` and ``predict_prompts``) and, in training, their share of the batch to
the loss dict as ``used_<sensor>`` (logged, not summed into the loss).

With a text-routed fusion the fused map depends on the prompt, so ``predict_prompts`` runs
voxelization, the encoders and the scatter once per frame and the fusion, backbone, neck and
head on the K prompts; with a text-free fusion the backbone also runs once.
"""

from __future__ import annotations

from typing import Dict, List, Mapping, Optional, Sequence, Union

import torch
from mmdet3d.models.detectors import Base3DDetector
from mmdet3d.registry import MODELS
from mmdet3d.structures import Det3DDataSample
from torch import Tensor, nn

from .text_conditioned import TextConditionedMixin

#: Input keys of the non-reference sensors: ``points_<sensor>`` and ``voxels_<sensor>``.
POINTS_PREFIX = 'points_'
VOXELS_PREFIX = 'voxels_'


def points_key(sensor: str) -> str:
    """Input key of a non-reference sensor's clouds, ``points_<sensor>``."""
    return POINTS_PREFIX + sensor


def voxels_key(sensor: str) -> str:
    """Input key of a non-reference sensor's voxels, ``voxels_<sensor>``."""
    return VOXELS_PREFIX + sensor


class MultiSensorMixin:
    """A branch per point sensor and a sensor-fusion module in front of the stock backbone.

    Use through `build_multi_sensor_detector` (registered as
    ``MultiSensorTextConditioned3DDetector``), which mixes this class and
    `TextConditionedMixin` into the stock detector class.

    Args:
        sensors: The other sensors' branches,
            ``{name: dict(voxel_encoder=..., middle_encoder=...)}``
            (any registered mmdet3d voxel / pillar encoder and middle encoder; the middle
            encoder must scatter to the reference branch's BEV grid).
        sensor_fusion: Config of the sensor-fusion module; ``sensors`` defaults to
            ``[reference_sensor, *sensors]``, ``in_channels`` to each middle encoder's
            ``in_channels`` (PointPillarsScatter; set it for other middle encoders),
            ``out_channels`` to the backbone's ``in_channels`` and, for a fusion that uses the
            text, ``text_channels`` to the text encoder's ``out_channels``.
        reference_sensor: Name of the sensor of ``points`` / ``voxels`` (the stock branch).
        sensor_dropout: Probability of dropping each sensor of a training sample (one float
            for all, or ``{name: p}``); a sample always keeps at least one present sensor.
        **kwargs: `TextConditionedMixin`'s and the stock detector's arguments.
    """

    def __init__(
        self,
        *args,
        sensors: Mapping[str, dict],
        sensor_fusion: dict,
        reference_sensor: str = 'radar',
        sensor_dropout: Union[float, Mapping[str, float]] = 0.0,
        **kwargs,
    ) -> None:
        super().__init__(*args, **kwargs)
        name = type(self).__name__
        sensors = dict(sensors)
        if not sensors:
            raise ValueError(f'{name}: sensors names no branch besides the reference sensor')
        if reference_sensor in sensors:
            raise ValueError(
                f'{name}: the reference sensor {reference_sensor!r} is the stock branch; '
                f'do not list it in sensors'
            )
        prefix = 'pts_' if self.backbone_attr == 'pts_backbone' else ''
        self._branch_attrs = (prefix + 'voxel_encoder', prefix + 'middle_encoder')
        for attr in self._branch_attrs:
            if not isinstance(getattr(self, attr, None), nn.Module):
                raise TypeError(
                    f'{name}: the stock detector has no {attr} to be the reference branch'
                )
        self.reference_sensor = reference_sensor
        self.sensor_names: List[str] = [reference_sensor, *sensors]
        branches = {}
        for sensor, cfg in sensors.items():
            missing = {'voxel_encoder', 'middle_encoder'} - set(cfg)
            if missing:
                raise ValueError(f'{name}: sensors.{sensor} needs {sorted(missing)}')
            branches[sensor] = nn.ModuleDict(
                dict(
                    voxel_encoder=MODELS.build(cfg['voxel_encoder']),
                    middle_encoder=MODELS.build(cfg['middle_encoder']),
                )
            )
        self.sensor_branches = nn.ModuleDict(branches)

        fusion = dict(sensor_fusion)
        fusion.setdefault('sensors', list(self.sensor_names))
        if list(fusion['sensors']) != self.sensor_names:
            raise ValueError(
                f'{name}: sensor_fusion.sensors {list(fusion["sensors"])} must be the '
                f'reference sensor then the branches, {self.sensor_names}'
            )
        if 'in_channels' not in fusion:
            middle = [kwargs.get(self._branch_attrs[1]) or {}]
            middle += [cfg['middle_encoder'] for cfg in sensors.values()]
            if not all(m.get('type') == 'PointPillarsScatter' for m in middle):
                raise ValueError(
                    f'{name}: set sensor_fusion.in_channels (the BEV channels of each sensor); '
                    f'only PointPillarsScatter middle encoders say theirs'
                )
            fusion['in_channels'] = [int(m['in_channels']) for m in middle]
        backbone_in = (kwargs.get(self.backbone_attr) or {}).get('in_channels')
        fusion.setdefault('out_channels', backbone_in)
        if fusion['out_channels'] is None:
            raise ValueError(f'{name}: set sensor_fusion.out_channels (the backbone input)')
        if backbone_in is not None and int(fusion['out_channels']) != int(backbone_in):
            raise ValueError(
                f'{name}: sensor_fusion.out_channels={fusion["out_channels"]} but the '
                f'{self.backbone_attr} takes in_channels={backbone_in}'
            )
        fusion_cls = MODELS.get(fusion['type'])
        if getattr(fusion_cls, 'uses_text', False):
            fusion.setdefault('text_channels', self.text_encoder.out_channels)
        self.sensor_fusion = MODELS.build(fusion)
        self.sensor_dropout = self._dropout_probs(sensor_dropout)
        self._sensors_used: Optional[Tensor] = None

    def _dropout_probs(self, dropout: Union[float, Mapping[str, float]]) -> Dict[str, float]:
        if isinstance(dropout, Mapping):
            unknown = set(dropout) - set(self.sensor_names)
            if unknown:
                raise ValueError(
                    f'{type(self).__name__}: sensor_dropout names unknown sensors {sorted(unknown)}'
                )
            probs = {s: float(dropout.get(s, 0.0)) for s in self.sensor_names}
        else:
            probs = {s: float(dropout) for s in self.sensor_names}
        bad = {s: p for s, p in probs.items() if not 0.0 <= p < 1.0}
        if bad:
            raise ValueError(f'{type(self).__name__}: sensor_dropout must be in [0, 1), got {bad}')
        return probs

    # ------------------------------------------------------------------ branches
    def _voxels_of(self, sensor: str, batch_inputs_dict: dict) -> Optional[dict]:
        key = 'voxels' if sensor == self.reference_sensor else voxels_key(sensor)
        voxel_dict = batch_inputs_dict.get(key)
        if voxel_dict is None:
            has_points = sensor != self.reference_sensor and points_key(sensor) in batch_inputs_dict
            if has_points:
                raise ValueError(
                    f'{type(self).__name__}: {points_key(sensor)} came without {key}; use '
                    f'MultiSensorDataPreprocessor with sensor_voxel_layers.{sensor}'
                )
            return None
        if 'num_points' not in voxel_dict:
            raise ValueError(
                f'{type(self).__name__}: {key} is not a hard voxelization (num_points missing); '
                f'the sensor branches take voxel_type="hard"'
            )
        return voxel_dict

    def sensor_bev_maps(self, batch_inputs_dict: dict) -> tuple:
        """Every sensor's BEV map and which samples have the sensor.

        Args:
            batch_inputs_dict: The data preprocessor's inputs (``points``, ``voxels``,
                ``points_<sensor>``, ``voxels_<sensor>``).

        Returns:
            ``(maps, valid)``: ``{sensor: (B, C_s, H, W)}`` (zeros for a sensor without any
            voxel in the batch) and the ``(B, S)`` bool mask of the samples with at least one
            voxel of each sensor.
        """
        batch_size = len(batch_inputs_dict['points'])
        maps: Dict[str, Optional[Tensor]] = {}
        valid = []
        ref = getattr(self, self._branch_attrs[0])
        device = next(ref.parameters(), torch.zeros(())).device
        for sensor in self.sensor_names:
            voxel_dict = self._voxels_of(sensor, batch_inputs_dict)
            present = torch.zeros(batch_size, dtype=torch.bool, device=device)
            if voxel_dict is not None and voxel_dict['coors'].shape[0] > 0:
                coors = voxel_dict['coors']
                present[coors[:, 0].long().unique()] = True
                if sensor == self.reference_sensor:
                    encoder, middle = (getattr(self, a) for a in self._branch_attrs)
                else:
                    encoder = self.sensor_branches[sensor]['voxel_encoder']
                    middle = self.sensor_branches[sensor]['middle_encoder']
                feats = encoder(voxel_dict['voxels'], voxel_dict['num_points'], coors)
                maps[sensor] = middle(feats, coors, batch_size)
            else:
                maps[sensor] = None
            valid.append(present)
        built = [m for m in maps.values() if m is not None]
        if not built:
            raise ValueError(
                f'{type(self).__name__}: no sensor has a point in range in any sample of the '
                f'batch ({self.sensor_names})'
            )
        ref_map = built[0]
        for s, sensor in enumerate(self.sensor_names):
            if maps[sensor] is None:  # same grid, this sensor's channels
                shape = (batch_size, self.sensor_fusion.in_channels[s], *ref_map.shape[2:])
                maps[sensor] = ref_map.new_zeros(shape)
        return maps, torch.stack(valid, dim=1)

    def drop_sensors(self, valid: Tensor) -> Tensor:
        """Sensor dropout: each present sensor dropped with its probability, one always kept.

        Args:
            valid: ``(B, S)`` bool, the sensors present.

        Returns:
            ``(B, S)`` bool, a subset of ``valid`` that keeps at least one sensor of every
            sample that had one.
        """
        probs = valid.new_tensor(
            [self.sensor_dropout[s] for s in self.sensor_names], dtype=torch.float
        )
        if not (probs > 0).any():
            return valid
        keep = valid & (torch.rand(valid.shape, device=valid.device) >= probs)
        lost = valid.any(1) & ~keep.any(1)
        if lost.any():  # keep one of the present sensors, drawn uniformly
            scores = torch.rand(valid.shape, device=valid.device).masked_fill(~valid, -1.0)
            choice = torch.nn.functional.one_hot(scores.argmax(1), valid.shape[1]).bool()
            keep = torch.where(lost[:, None], choice, keep)
        return keep

    def fuse_sensors(self, batch_inputs_dict: dict) -> Tensor:
        """The fused BEV map the backbone reads.

        Returns:
            ``(B, C, H, W)``, or ``(K, C, H, W)`` with a text-routed fusion under K prompts
            (`predict_prompts`).
        """
        maps, valid = self.sensor_bev_maps(batch_inputs_dict)
        if self.training:
            valid = self.drop_sensors(valid)
        self._sensors_used = valid
        if not self.sensor_fusion.uses_text:
            return self.sensor_fusion(maps, valid)
        ctx = self._text_context
        if ctx is None:
            raise RuntimeError(
                f'{type(self).__name__}: the text-routed sensor fusion ran without prompts; call '
                f'loss(), predict() or predict_prompts()'
            )
        if ctx.frame_index is not None:  # K prompts on few frames: expand, then no re-indexing
            maps = {s: m.index_select(0, ctx.frame_index) for s, m in maps.items()}
            valid = valid.index_select(0, ctx.frame_index)
            self._text_context = ctx.expanded()
        return self.sensor_fusion(maps, valid, ctx.text)

    def extract_feat(self, batch_inputs_dict: dict, *args, **kwargs):
        """Branches, sensor fusion, backbone (with the text fusion hook) and neck.

        Returns what the stock ``extract_feat`` does: the neck's maps, or for MVX-style
        detectors ``(None, maps)`` (no image branch).
        """
        x = getattr(self, self.backbone_attr)(self.fuse_sensors(batch_inputs_dict))
        if self.backbone_attr == 'pts_backbone':
            if self.with_pts_neck:
                x = self.pts_neck(x)
            return None, x
        if self.with_neck:
            x = self.neck(x)
        return x

    # ------------------------------------------------------------------ records
    def _record_sensors(
        self, samples: Sequence[Det3DDataSample], one_frame: bool = False
    ) -> Optional[Tensor]:
        """Write each sample's ``metainfo['sensors_used']`` from the last `fuse_sensors`.

        Args:
            samples: The samples of the call (B, or K prompts of one frame).
            one_frame: Every sample is of the first frame (`predict_prompts`).

        Returns:
            The ``(B, S)`` bool mask of the sensors used (None if no fusion ran).
        """
        used, self._sensors_used = self._sensors_used, None
        if used is None:
            return None
        rows = used.tolist()
        for i, sample in enumerate(samples):
            row = rows[0 if one_frame else i]
            sample.set_metainfo(
                dict(sensors_used=[s for s, ok in zip(self.sensor_names, row) if ok])
            )
        return used

    def loss(self, batch_inputs_dict: dict, batch_data_samples: List[Det3DDataSample], **kwargs):
        """The stock ``loss`` with the prompts, plus ``used_<sensor>``.

        ``used_<sensor>`` is the batch's share of samples that used the sensor (logged, not
        part of the loss: mmengine sums only the keys containing ``loss``).
        """
        self._sensors_used = None
        losses = super().loss(batch_inputs_dict, batch_data_samples, **kwargs)
        used = self._record_sensors(batch_data_samples).float().mean(0)
        for s, sensor in enumerate(self.sensor_names):
            losses[f'used_{sensor}'] = used[s].detach()
        return losses

    def predict(self, batch_inputs_dict: dict, batch_data_samples: List[Det3DDataSample], **kwargs):
        """The stock ``predict`` with the prompts; records ``metainfo['sensors_used']``."""
        self._sensors_used = None
        results = super().predict(batch_inputs_dict, batch_data_samples, **kwargs)
        self._record_sensors(results)
        return results

    @torch.no_grad()
    def predict_prompts(
        self, data: dict, prompts: Sequence[str], prompt_ids: Optional[Sequence[str]] = None
    ) -> List[Det3DDataSample]:
        """K prompts on one frame, the sensor branches once (see `TextConditionedMixin`).

        Every result records ``metainfo['sensors_used']``.
        """
        self._sensors_used = None
        results = super().predict_prompts(data, prompts, prompt_ids)
        self._record_sensors(results, one_frame=True)
        return results


_CLASSES: Dict[type, type] = {}


def multi_sensor_class(base: type) -> type:
    """The multi-sensor, text-conditioned subclass of a detector class.

    Created once per class, with the module-level name ``MultiSensorTextConditioned<Base>``
    so that models pickle.

    Args:
        base: A registered mmdet3d voxel detector class (``VoxelNet``-style with
            ``voxel_encoder`` / ``middle_encoder`` / ``backbone``, or MVX-style such as
            ``CenterPoint`` with ``pts_*``).

    Raises:
        TypeError: ``base`` is not a ``Base3DDetector`` subclass.
    """
    if not (isinstance(base, type) and issubclass(base, Base3DDetector)):
        raise TypeError(
            f'multi-sensor detection needs an mmdet3d Base3DDetector class, got {base!r}'
        )
    cls = _CLASSES.get(base)
    if cls is None:
        name = f'MultiSensorTextConditioned{base.__name__}'
        cls = type(
            name,
            (MultiSensorMixin, TextConditionedMixin, base),
            {
                '__module__': __name__,
                '__qualname__': name,
                '__doc__': f'{base.__name__} with several point sensors and prompts '
                '(see MultiSensorMixin).',
            },
        )
        _CLASSES[base] = cls
        globals()[name] = cls
    return cls


@MODELS.register_module(name='MultiSensorTextConditioned3DDetector')
def build_multi_sensor_detector(
    detector_type: str,
    sensors: Mapping[str, dict],
    sensor_fusion: dict,
    text_encoder: dict,
    fusion: dict,
    reference_sensor: str = 'radar',
    sensor_dropout: Union[float, Mapping[str, float]] = 0.0,
    **detector_cfg,
) -> nn.Module:
    """Build a multi-sensor, text-conditioned version of a registered mmdet3d detector.

    Args:
        detector_type: Registered detector class, e.g. ``'CenterPoint'`` or ``'VoxelNet'``.
        sensors: The non-reference sensors' branches (see `MultiSensorMixin`).
        sensor_fusion: Sensor-fusion module config.
        text_encoder: Prompt encoder config.
        fusion: Text fusion config (see `TextConditionedMixin`).
        reference_sensor: The sensor of ``points``: the stock branch.
        sensor_dropout: Training-time sensor dropout.
        **detector_cfg: `TextConditionedMixin`'s other options (``prompt_key``,
            ``fuse_at``) and everything the stock detector takes.

    Returns:
        An instance of ``MultiSensorTextConditioned<detector_type>``.
    """
    base = MODELS.get(detector_type)
    if base is None:
        raise KeyError(
            f'MultiSensorTextConditioned3DDetector: detector_type {detector_type!r} is not a '
            f'registered mmdet3d model'
        )
    return multi_sensor_class(base)(
        sensors=sensors,
        sensor_fusion=sensor_fusion,
        reference_sensor=reference_sensor,
        sensor_dropout=sensor_dropout,
        text_encoder=text_encoder,
        fusion=fusion,
        **detector_cfg,
    )
